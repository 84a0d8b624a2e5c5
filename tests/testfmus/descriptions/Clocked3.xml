<?xml version="1.0" encoding="UTF-8"?>
<!-- Clocked3: Co-Simulation with event mode and one triggered input clock; ticks counts the
     event iterations in which the clock was active. It exists so that an importer's refusal
     of clocks can be tested. -->
<fmiModelDescription
  fmiVersion="3.0"
  modelName="Clocked3"
  instantiationToken="{beb7e202-6738-47e6-b960-b3ecdfd50b86}"
  description="Co-Simulation with event mode and an input clock"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat">

  <CoSimulation
    modelIdentifier="Clocked3"
    canHandleVariableCommunicationStepSize="true"
    hasEventMode="true"
    canGetAndSetFMUState="true"
    canSerializeFMUState="true"/>

  <LogCategories>
    <Category name="logEvents" description="Information about events and steps"/>
    <Category name="logStatusWarning" description="Warnings"/>
    <Category name="logStatusDiscard" description="Why a call returned fmi3Discard"/>
    <Category name="logStatusError" description="Why a call returned fmi3Error"/>
    <Category name="logStatusFatal" description="Why a call returned fmi3Fatal"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>

  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time"/>
    <Clock name="tick" valueReference="1" causality="input" variability="discrete" intervalVariability="triggered" description="Input clock, set with fmi3SetClock in Event Mode"/>
    <Float64 name="ticks" valueReference="2" causality="output" variability="discrete" description="Number of event iterations in which tick was active"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="2" dependencies=""/>
    <InitialUnknown valueReference="2" dependencies=""/>
  </ModelStructure>

</fmiModelDescription>
