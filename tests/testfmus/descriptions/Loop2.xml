<?xml version="1.0" encoding="UTF-8"?>
<!-- Loop2: y = a u + b with direct feedthrough; two instances in a loop have the fixed point
     y1 = (a1 b2 + b1) / (1 - a1 a2). Value reference = variable index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Loop2"
  guid="{e86427cf-8bd3-43ad-ae6a-b6fe663e3503}"
  description="An affine map with direct feedthrough, for algebraic loops"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="Loop2"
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
    <!-- 2 --> <ScalarVariable name="u" valueReference="1" causality="input" variability="continuous" description="Input"><Real start="0"/></ScalarVariable>
    <!-- 3 --> <ScalarVariable name="y" valueReference="2" causality="output" variability="continuous" description="a * u + b"><Real/></ScalarVariable>
    <!-- 4 --> <ScalarVariable name="a" valueReference="3" causality="parameter" variability="fixed" description="Slope"><Real start="0.5"/></ScalarVariable>
    <!-- 5 --> <ScalarVariable name="b" valueReference="4" causality="parameter" variability="fixed" description="Offset"><Real start="1"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies="2"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3" dependencies="2 4 5"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
