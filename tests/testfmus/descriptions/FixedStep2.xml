<?xml version="1.0" encoding="UTF-8"?>
<!-- FixedStep2: doStep accepts only communicationStepSize = 0.1 (the DefaultExperiment
     stepSize); any other size returns fmi2Error with a message. Value reference = variable
     index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="FixedStep2"
  guid="{5e5219c0-76ff-4613-86aa-50b1a19a946a}"
  description="Accepts only the communication step size 0.1"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="FixedStep2"
    canHandleVariableCommunicationStepSize="false"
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
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
