<?xml version="1.0" encoding="UTF-8"?>
<!-- Types2: one input and one output of each FMI 2 type with direct feedthrough, and outputs
     that change only at doStep. Value reference = variable index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Types2"
  guid="{a0a34442-b92f-4c13-8bbd-3bb2802ee31c}"
  description="Every FMI 2 type through direct feedthrough; counter, toggle, label change per step"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="Types2"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"/>

  <TypeDefinitions>
    <SimpleType name="Color" description="A small enumeration">
      <Enumeration>
        <Item name="red" value="1" description="Red"/>
        <Item name="green" value="2" description="Green"/>
        <Item name="blue" value="3" description="Blue"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>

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
    <!-- 2 --> <ScalarVariable name="u_real" valueReference="1" causality="input" variability="continuous" description="Real input"><Real start="0"/></ScalarVariable>
    <!-- 3 --> <ScalarVariable name="u_int" valueReference="2" causality="input" variability="discrete" description="Integer input"><Integer start="0"/></ScalarVariable>
    <!-- 4 --> <ScalarVariable name="u_bool" valueReference="3" causality="input" variability="discrete" description="Boolean input"><Boolean start="false"/></ScalarVariable>
    <!-- 5 --> <ScalarVariable name="u_str" valueReference="4" causality="input" variability="discrete" description="String input (at most 255 bytes)"><String start=""/></ScalarVariable>
    <!-- 6 --> <ScalarVariable name="u_enum" valueReference="5" causality="input" variability="discrete" description="Enumeration input"><Enumeration declaredType="Color" start="1"/></ScalarVariable>
    <!-- 7 --> <ScalarVariable name="y_real" valueReference="6" causality="output" variability="continuous" description="gain * u_real + offset"><Real/></ScalarVariable>
    <!-- 8 --> <ScalarVariable name="y_int" valueReference="7" causality="output" variability="discrete" description="u_int + int_offset"><Integer/></ScalarVariable>
    <!-- 9 --> <ScalarVariable name="y_bool" valueReference="8" causality="output" variability="discrete" description="not u_bool"><Boolean/></ScalarVariable>
    <!-- 10 --> <ScalarVariable name="y_str" valueReference="9" causality="output" variability="discrete" description="prefix + u_str (cut at 255 bytes)"><String/></ScalarVariable>
    <!-- 11 --> <ScalarVariable name="y_enum" valueReference="10" causality="output" variability="discrete" description="u_enum"><Enumeration declaredType="Color"/></ScalarVariable>
    <!-- 12 --> <ScalarVariable name="counter" valueReference="11" causality="output" variability="discrete" description="Number of completed doSteps"><Integer/></ScalarVariable>
    <!-- 13 --> <ScalarVariable name="toggle" valueReference="12" causality="output" variability="discrete" description="false at the start, flips at each doStep"><Boolean/></ScalarVariable>
    <!-- 14 --> <ScalarVariable name="label" valueReference="13" causality="output" variability="discrete" description="&quot;step &lt;counter&gt;&quot;"><String/></ScalarVariable>
    <!-- 15 --> <ScalarVariable name="t_out" valueReference="14" causality="output" variability="continuous" description="The time"><Real/></ScalarVariable>
    <!-- 16 --> <ScalarVariable name="gain" valueReference="15" causality="parameter" variability="tunable" description="Gain of y_real"><Real start="2"/></ScalarVariable>
    <!-- 17 --> <ScalarVariable name="offset" valueReference="16" causality="parameter" variability="fixed" description="Offset of y_real"><Real start="0.5"/></ScalarVariable>
    <!-- 18 --> <ScalarVariable name="int_offset" valueReference="17" causality="parameter" variability="fixed" description="Offset of y_int"><Integer start="10"/></ScalarVariable>
    <!-- 19 --> <ScalarVariable name="prefix" valueReference="18" causality="parameter" variability="fixed" description="Prefix of y_str"><String start="pre:"/></ScalarVariable>
    <!-- 20 --> <ScalarVariable name="flag" valueReference="19" causality="parameter" variability="fixed" description="A Boolean parameter that is only stored (read it back)"><Boolean start="true"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="7" dependencies="2"/>
      <Unknown index="8" dependencies="3"/>
      <Unknown index="9" dependencies="4"/>
      <Unknown index="10" dependencies="5"/>
      <Unknown index="11" dependencies="6"/>
      <Unknown index="12" dependencies=""/>
      <Unknown index="13" dependencies=""/>
      <Unknown index="14" dependencies=""/>
      <Unknown index="15" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="7" dependencies="2 16 17"/>
      <Unknown index="8" dependencies="3 18"/>
      <Unknown index="9" dependencies="4"/>
      <Unknown index="10" dependencies="5 19"/>
      <Unknown index="11" dependencies="6"/>
      <Unknown index="12" dependencies=""/>
      <Unknown index="13" dependencies=""/>
      <Unknown index="14" dependencies=""/>
      <Unknown index="15"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
