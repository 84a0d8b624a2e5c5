<?xml version="1.0" encoding="UTF-8"?>
<!-- Stop3: the first fmi3DoStep that would pass t_stop stops at t_stop and returns fmi3OK with
     terminateSimulation = true and lastSuccessfulTime = t_stop (earlyReturn = true only if the
     importer allowed early return). -->
<fmiModelDescription
  fmiVersion="3.0"
  modelName="Stop3"
  instantiationToken="{6131dd26-7e26-4cc1-a0d7-24237e2dc5be}"
  description="Asks the importer to stop at t_stop (terminateSimulation)"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat">

  <CoSimulation
    modelIdentifier="Stop3"
    canHandleVariableCommunicationStepSize="true"
    mightReturnEarlyFromDoStep="true"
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
    <Float64 name="y" valueReference="1" causality="output" variability="continuous" description="The time"/>
    <Int32 name="counter" valueReference="2" causality="output" variability="discrete" description="Number of doSteps that advanced time"/>
    <Float64 name="t_stop" valueReference="3" causality="parameter" variability="fixed" start="0.5" description="Time at which the FMU asks to stop"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="1" dependencies=""/>
    <Output valueReference="2" dependencies=""/>
    <InitialUnknown valueReference="1"/>
    <InitialUnknown valueReference="2" dependencies=""/>
  </ModelStructure>

</fmiModelDescription>
