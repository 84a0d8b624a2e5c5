<?xml version="1.0" encoding="UTF-8"?>
<!-- TimeEvents2 (Model Exchange only): der(x) = rate, rate alternates between +1 and -1 at the
     time events t0 + k period announced through nextEventTime; x is a triangle wave. Value
     reference = variable index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="TimeEvents2"
  guid="{1d949fc2-806c-4bc3-811f-3e0c7162ae5b}"
  description="Time events every period: a triangle wave"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <ModelExchange
    modelIdentifier="TimeEvents2"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"/>

  <LogCategories>
    <Category name="logEvents" description="Information about events and steps"/>
    <Category name="logStatusWarning" description="Warnings"/>
    <Category name="logStatusDiscard" description="Why a call returned fmi2Discard"/>
    <Category name="logStatusError" description="Why a call returned fmi2Error"/>
    <Category name="logStatusFatal" description="Why a call returned fmi2Fatal"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="1"/>

  <ModelVariables>
    <!-- 1 --> <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time"><Real/></ScalarVariable>
    <!-- 2 --> <ScalarVariable name="x" valueReference="1" causality="output" variability="continuous" description="Triangle wave, x(t0) = 0"><Real/></ScalarVariable>
    <!-- 3 --> <ScalarVariable name="der(x)" valueReference="2" causality="local" variability="continuous" description="rate"><Real derivative="2"/></ScalarVariable>
    <!-- 4 --> <ScalarVariable name="rate" valueReference="3" causality="output" variability="discrete" description="+1 or -1, changes sign at each time event"><Real/></ScalarVariable>
    <!-- 5 --> <ScalarVariable name="period" valueReference="4" causality="parameter" variability="fixed" description="Time between two time events (&gt; 0)"><Real start="0.25"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies="2"/>
      <Unknown index="4" dependencies=""/>
    </Outputs>
    <Derivatives>
      <Unknown index="3" dependencies=""/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
