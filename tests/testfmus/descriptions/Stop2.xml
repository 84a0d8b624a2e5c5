<?xml version="1.0" encoding="UTF-8"?>
<!-- Stop2: the first doStep that would pass t_stop stops at t_stop and returns fmi2Discard;
     fmi2GetBooleanStatus(fmi2Terminated) is then true and fmi2GetRealStatus(
     fmi2LastSuccessfulTime) is t_stop. Value reference = variable index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Stop2"
  guid="{98bdcf7d-1fb9-4ffa-ae89-2e9cd9ef21a3}"
  description="Asks the master to stop at t_stop (fmi2Discard + fmi2Terminated)"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="Stop2"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"/>

  <LogCategories>
    <Category name="logEvents" description="Information about events and steps"/>
    <Category name="logStatusWarning" description="Warnings"/>
    <Category name="logStatusDiscard" description="Why a call returned fmi2Discard"/>
    <Category name="logStatusError" description="Why a call returned fmi2Error"/>
    <Category name="logStatusFatal" description="Why a call returned fmi2Fatal"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>

  <ModelVariables>
    <!-- 1 --> <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time"><Real/></ScalarVariable>
    <!-- 2 --> <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" description="The time"><Real/></ScalarVariable>
    <!-- 3 --> <ScalarVariable name="counter" valueReference="2" causality="output" variability="discrete" description="Number of doSteps that advanced time"><Integer/></ScalarVariable>
    <!-- 4 --> <ScalarVariable name="t_stop" valueReference="3" causality="parameter" variability="fixed" description="Time at which the FMU asks to stop"><Real start="0.5"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2"/>
      <Unknown index="3" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
