<?xml version="1.0" encoding="UTF-8"?>
<!-- Feedthrough2: y_direct = k u depends on u; x with dx/dt = -x/tau + u (integrated exactly
     with u held over each step) depends on no input. Value reference = variable index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Feedthrough2"
  guid="{4c35c336-0262-4b36-a901-af1ab68af3ad}"
  description="One output with direct feedthrough, one first-order lag without"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="Feedthrough2"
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

  <DefaultExperiment startTime="0" stopTime="2" stepSize="0.1"/>

  <ModelVariables>
    <!-- 1 --> <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time"><Real/></ScalarVariable>
    <!-- 2 --> <ScalarVariable name="u" valueReference="1" causality="input" variability="continuous" description="Input"><Real start="0"/></ScalarVariable>
    <!-- 3 --> <ScalarVariable name="y_direct" valueReference="2" causality="output" variability="continuous" description="k * u (direct feedthrough)"><Real/></ScalarVariable>
    <!-- 4 --> <ScalarVariable name="x" valueReference="3" causality="output" variability="continuous" description="First-order lag: dx/dt = -x/tau + u, x(0) = x0"><Real/></ScalarVariable>
    <!-- 5 --> <ScalarVariable name="k" valueReference="4" causality="parameter" variability="tunable" description="Gain of y_direct"><Real start="2"/></ScalarVariable>
    <!-- 6 --> <ScalarVariable name="tau" valueReference="5" causality="parameter" variability="fixed" description="Time constant of x (&gt; 0)"><Real start="0.5"/></ScalarVariable>
    <!-- 7 --> <ScalarVariable name="x0" valueReference="6" causality="parameter" variability="fixed" description="Initial value of x"><Real start="1"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies="2"/>
      <Unknown index="4" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3" dependencies="2 5"/>
      <Unknown index="4" dependencies="7"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
