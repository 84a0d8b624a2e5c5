<?xml version="1.0" encoding="UTF-8"?>
<!-- Integrator2 (Model Exchange and Co-Simulation): der(x) = gain u, x(t0) = x0, y = x (no
     direct feedthrough). Co-Simulation integrates exactly with u held over each step. Value
     reference = variable index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Integrator2"
  guid="{6f65606a-915b-42cd-b4ee-c534bcc5d10b}"
  description="An integrator, for both Model Exchange and Co-Simulation"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <ModelExchange
    modelIdentifier="Integrator2"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"/>

  <CoSimulation
    modelIdentifier="Integrator2"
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

  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>

  <ModelVariables>
    <!-- 1 --> <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time"><Real/></ScalarVariable>
    <!-- 2 --> <ScalarVariable name="u" valueReference="1" causality="input" variability="continuous" description="Input"><Real start="0"/></ScalarVariable>
    <!-- 3 --> <ScalarVariable name="x" valueReference="2" causality="local" variability="continuous" description="State, x(t0) = x0"><Real/></ScalarVariable>
    <!-- 4 --> <ScalarVariable name="der(x)" valueReference="3" causality="local" variability="continuous" description="gain * u"><Real derivative="3"/></ScalarVariable>
    <!-- 5 --> <ScalarVariable name="y" valueReference="4" causality="output" variability="continuous" description="x (no direct feedthrough)"><Real/></ScalarVariable>
    <!-- 6 --> <ScalarVariable name="gain" valueReference="5" causality="parameter" variability="fixed" description="Gain"><Real start="1"/></ScalarVariable>
    <!-- 7 --> <ScalarVariable name="x0" valueReference="6" causality="parameter" variability="fixed" description="Initial value of x"><Real start="0"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="5" dependencies="3"/>
    </Outputs>
    <Derivatives>
      <Unknown index="4" dependencies="2"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="3" dependencies="7"/>
      <Unknown index="4" dependencies="2 6"/>
      <Unknown index="5" dependencies="7"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
