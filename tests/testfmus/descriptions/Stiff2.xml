<?xml version="1.0" encoding="UTF-8"?>
<!-- Stiff2 (Model Exchange only): der(x1) = -x1 + x2, der(x2) = -k x2, x(0) = (1, 1).
     x2 = exp(-k t), x1 = (k exp(-t) - exp(-k t)) / (k - 1). Value reference = variable
     index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Stiff2"
  guid="{089365f6-34f9-4a5e-9ee8-70aff360458f}"
  description="A linear stiff system with a closed-form solution"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <ModelExchange
    modelIdentifier="Stiff2"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"/>

  <LogCategories>
    <Category name="logEvents" description="Information about events and steps"/>
    <Category name="logStatusWarning" description="Warnings"/>
    <Category name="logStatusDiscard" description="Why a call returned fmi2Discard"/>
    <Category name="logStatusError" description="Why a call returned fmi2Error"/>
    <Category name="logStatusFatal" description="Why a call returned fmi2Fatal"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="1" tolerance="1e-8"/>

  <ModelVariables>
    <!-- 1 --> <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time"><Real/></ScalarVariable>
    <!-- 2 --> <ScalarVariable name="x1" valueReference="1" causality="output" variability="continuous" description="Slow state, x1(0) = 1"><Real/></ScalarVariable>
    <!-- 3 --> <ScalarVariable name="der(x1)" valueReference="2" causality="local" variability="continuous" description="-x1 + x2"><Real derivative="2"/></ScalarVariable>
    <!-- 4 --> <ScalarVariable name="x2" valueReference="3" causality="output" variability="continuous" description="Fast state, x2(0) = 1"><Real/></ScalarVariable>
    <!-- 5 --> <ScalarVariable name="der(x2)" valueReference="4" causality="local" variability="continuous" description="-k * x2"><Real derivative="4"/></ScalarVariable>
    <!-- 6 --> <ScalarVariable name="k" valueReference="5" causality="parameter" variability="fixed" description="Stiffness: rate of the fast state"><Real start="1e4"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies="2"/>
      <Unknown index="4" dependencies="4"/>
    </Outputs>
    <Derivatives>
      <Unknown index="3" dependencies="2 4"/>
      <Unknown index="5" dependencies="4"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies="6"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
