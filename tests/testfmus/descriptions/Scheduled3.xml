<?xml version="1.0" encoding="UTF-8"?>
<!-- Scheduled3: Scheduled Execution only (no Co-Simulation or Model Exchange element).
     fmi3ActivateModelPartition(tick, t) counts the activations and records t. -->
<fmiModelDescription
  fmiVersion="3.0"
  modelName="Scheduled3"
  instantiationToken="{93ecb431-668c-452d-9f5c-30ed06ad4230}"
  description="Scheduled Execution only: one triggered input clock and its model partition"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat">

  <ScheduledExecution
    modelIdentifier="Scheduled3"
    canGetAndSetFMUState="true"
    canSerializeFMUState="true"/>

  <LogCategories>
    <Category name="logEvents" description="Information about events and steps"/>
    <Category name="logStatusWarning" description="Warnings"/>
    <Category name="logStatusDiscard" description="Why a call returned fmi3Discard"/>
    <Category name="logStatusError" description="Why a call returned fmi3Error"/>
    <Category name="logStatusFatal" description="Why a call returned fmi3Fatal"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="1"/>

  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time"/>
    <Clock name="tick" valueReference="1" causality="input" variability="discrete" intervalVariability="triggered" description="Input clock: fmi3ActivateModelPartition(tick, t) runs the partition"/>
    <Int32 name="count" valueReference="2" causality="output" variability="discrete" clocks="1" description="Number of activations of the partition"/>
    <Float64 name="y" valueReference="3" causality="output" variability="discrete" clocks="1" description="Time of the last activation"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="2" dependencies=""/>
    <Output valueReference="3" dependencies=""/>
  </ModelStructure>

</fmiModelDescription>
