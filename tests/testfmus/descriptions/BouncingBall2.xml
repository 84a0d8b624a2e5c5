<?xml version="1.0" encoding="UTF-8"?>
<!-- BouncingBall2 (Model Exchange only): der(h) = v, der(v) = -g, event indicator z = h; at the
     event v := -e v; the ball rests once the rebound speed is below v_min. Impacts at
     t1 = sqrt(2 h0/g), t(k+1) = t(k) + 2 e^k v1/g with v1 = g t1. Value reference = variable
     index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="BouncingBall2"
  guid="{9af8d5fc-b708-4880-bd68-21c113769f27}"
  description="A bouncing ball with state events that comes to rest"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="1">

  <ModelExchange
    modelIdentifier="BouncingBall2"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"/>

  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
  </UnitDefinitions>

  <LogCategories>
    <Category name="logEvents" description="Information about events and steps"/>
    <Category name="logStatusWarning" description="Warnings"/>
    <Category name="logStatusDiscard" description="Why a call returned fmi2Discard"/>
    <Category name="logStatusError" description="Why a call returned fmi2Error"/>
    <Category name="logStatusFatal" description="Why a call returned fmi2Fatal"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="3" tolerance="1e-8"/>

  <ModelVariables>
    <!-- 1 --> <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time"><Real/></ScalarVariable>
    <!-- 2 --> <ScalarVariable name="h" valueReference="1" causality="output" variability="continuous" description="Height of the ball"><Real unit="m" reinit="true"/></ScalarVariable>
    <!-- 3 --> <ScalarVariable name="der(h)" valueReference="2" causality="local" variability="continuous" description="Derivative of h: v"><Real unit="m/s" derivative="2"/></ScalarVariable>
    <!-- 4 --> <ScalarVariable name="v" valueReference="3" causality="output" variability="continuous" description="Velocity of the ball (up is positive)"><Real unit="m/s" reinit="true"/></ScalarVariable>
    <!-- 5 --> <ScalarVariable name="der(v)" valueReference="4" causality="local" variability="continuous" description="Derivative of v: -g"><Real unit="m/s2" derivative="4"/></ScalarVariable>
    <!-- 6 --> <ScalarVariable name="g" valueReference="5" causality="parameter" variability="fixed" description="Gravity acceleration (&gt; 0)"><Real unit="m/s2" start="9.81"/></ScalarVariable>
    <!-- 7 --> <ScalarVariable name="e" valueReference="6" causality="parameter" variability="fixed" description="Coefficient of restitution (0 &lt;= e &lt; 1)"><Real start="0.7"/></ScalarVariable>
    <!-- 8 --> <ScalarVariable name="h0" valueReference="7" causality="parameter" variability="fixed" description="Initial height (the ball starts at rest)"><Real unit="m" start="1"/></ScalarVariable>
    <!-- 9 --> <ScalarVariable name="v_min" valueReference="8" causality="parameter" variability="fixed" description="Rebound speed below which the ball stays at rest"><Real unit="m/s" start="0.1"/></ScalarVariable>
    <!-- 10 --> <ScalarVariable name="z" valueReference="9" causality="local" variability="continuous" description="Event indicator: h while bouncing, 1 once at rest"><Real unit="m"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies="2"/>
      <Unknown index="4" dependencies="4"/>
    </Outputs>
    <Derivatives>
      <Unknown index="3" dependencies="4"/>
      <Unknown index="5" dependencies=""/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="2" dependencies="8"/>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies="6"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
