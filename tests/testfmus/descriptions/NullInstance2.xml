<?xml version="1.0" encoding="UTF-8"?>
<!-- NullInstance2: fmi2Instantiate logs a reason and returns NULL; every other function returns
     fmi2Error for a NULL component. Value reference = variable index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="NullInstance2"
  guid="{71097716-974c-4eac-8223-f093efa1cec8}"
  description="fmi2Instantiate always returns NULL (with a logged reason)"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="NullInstance2"
    canHandleVariableCommunicationStepSize="true"/>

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
    <!-- 2 --> <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" description="Never computed: there is never an instance"><Real/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
