<?xml version="1.0" encoding="UTF-8"?>
<!-- Experiment2: outputs what the master passed to fmi2SetupExperiment (stop_seen = -1 when
     stopTimeDefined is false). Value reference = variable index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Experiment2"
  guid="{83b45ac6-9166-4c9a-a59e-a6619bf3ba8d}"
  description="Reports the startTime and stopTime given to fmi2SetupExperiment"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="Experiment2"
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

  <DefaultExperiment startTime="1" stopTime="3" stepSize="0.25"/>

  <ModelVariables>
    <!-- 1 --> <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time"><Real/></ScalarVariable>
    <!-- 2 --> <ScalarVariable name="start_seen" valueReference="1" causality="output" variability="discrete" description="startTime passed to fmi2SetupExperiment"><Real/></ScalarVariable>
    <!-- 3 --> <ScalarVariable name="stop_seen" valueReference="2" causality="output" variability="discrete" description="stopTime passed to fmi2SetupExperiment, -1 if stopTimeDefined was false"><Real/></ScalarVariable>
    <!-- 4 --> <ScalarVariable name="y" valueReference="3" causality="output" variability="continuous" description="The time"><Real/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2"/>
      <Unknown index="3"/>
      <Unknown index="4"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
