<?xml version="1.0" encoding="UTF-8"?>
<!-- BouncingBall3 (Model Exchange only): der(h) = v, der(v) = -g, event indicator z = h; at the
     event v := -e v; the ball rests once the rebound speed is below v_min. Impacts at
     t1 = sqrt(2 h0/g), t(k+1) = t(k) + 2 e^k v1/g with v1 = g t1. -->
<fmiModelDescription
  fmiVersion="3.0"
  modelName="BouncingBall3"
  instantiationToken="{f1b2ee67-8e47-4137-b838-db00c63976d5}"
  description="A bouncing ball with state events that comes to rest"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat">

  <ModelExchange
    modelIdentifier="BouncingBall3"
    canGetAndSetFMUState="true"
    canSerializeFMUState="true"/>

  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
  </UnitDefinitions>

  <LogCategories>
    <Category name="logEvents" description="Information about events and steps"/>
    <Category name="logStatusWarning" description="Warnings"/>
    <Category name="logStatusDiscard" description="Why a call returned fmi3Discard"/>
    <Category name="logStatusError" description="Why a call returned fmi3Error"/>
    <Category name="logStatusFatal" description="Why a call returned fmi3Fatal"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="3" tolerance="1e-8"/>

  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time"/>
    <Float64 name="h" valueReference="1" causality="output" variability="continuous" unit="m" reinit="true" description="Height of the ball"/>
    <Float64 name="der(h)" valueReference="2" causality="local" variability="continuous" unit="m/s" derivative="1" description="Derivative of h: v"/>
    <Float64 name="v" valueReference="3" causality="output" variability="continuous" unit="m/s" reinit="true" description="Velocity of the ball (up is positive)"/>
    <Float64 name="der(v)" valueReference="4" causality="local" variability="continuous" unit="m/s2" derivative="3" description="Derivative of v: -g"/>
    <Float64 name="g" valueReference="5" causality="parameter" variability="fixed" unit="m/s2" start="9.81" description="Gravity acceleration (&gt; 0)"/>
    <Float64 name="e" valueReference="6" causality="parameter" variability="fixed" start="0.7" description="Coefficient of restitution (0 &lt;= e &lt; 1)"/>
    <Float64 name="h0" valueReference="7" causality="parameter" variability="fixed" unit="m" start="1" description="Initial height (the ball starts at rest)"/>
    <Float64 name="v_min" valueReference="8" causality="parameter" variability="fixed" unit="m/s" start="0.1" description="Rebound speed below which the ball stays at rest"/>
    <Float64 name="z" valueReference="9" causality="local" variability="continuous" unit="m" description="Event indicator: h while bouncing, 1 once at rest"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="1" dependencies="1"/>
    <Output valueReference="3" dependencies="3"/>
    <ContinuousStateDerivative valueReference="2" dependencies="3"/>
    <ContinuousStateDerivative valueReference="4" dependencies=""/>
    <InitialUnknown valueReference="1" dependencies="7"/>
    <InitialUnknown valueReference="2" dependencies=""/>
    <InitialUnknown valueReference="3" dependencies=""/>
    <InitialUnknown valueReference="4" dependencies="5"/>
    <EventIndicator valueReference="9" dependencies="1"/>
  </ModelStructure>

</fmiModelDescription>
