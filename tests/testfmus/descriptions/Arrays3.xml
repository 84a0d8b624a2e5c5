<?xml version="1.0" encoding="UTF-8"?>
<!-- Arrays3: array variables. n is a structural parameter (set it in Configuration Mode) giving
     the length of u and y = 2 u; M[i,j] = 10 i + j + time has the fixed shape 2x3 and is
     exchanged row-major; idx[i] = i * counter; g_out = gains * time. -->
<fmiModelDescription
  fmiVersion="3.0"
  modelName="Arrays3"
  instantiationToken="{5abd447f-0a2a-4013-ba57-56810910de68}"
  description="Arrays: one sized by a structural parameter, a 2-D output, array parameters"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat">

  <CoSimulation
    modelIdentifier="Arrays3"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true"
    canSerializeFMUState="true"/>

  <LogCategories>
    <Category name="logEvents" description="Information about events and steps"/>
    <Category name="logStatusWarning" description="Warnings"/>
    <Category name="logStatusDiscard" description="Why a call returned fmi3Discard"/>
    <Category name="logStatusError" description="Why a call returned fmi3Error"/>
    <Category name="logStatusFatal" description="Why a call returned fmi3Fatal"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>

  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time"/>
    <UInt64 name="n" valueReference="1" causality="structuralParameter" variability="fixed" start="3" min="1" max="8" description="Length of u and y (1..8); set it in Configuration Mode"/>
    <Float64 name="u" valueReference="2" causality="input" variability="continuous" start="1 2 3" description="Input vector of length n; element i (1-based) starts at i">
      <Dimension valueReference="1"/>
    </Float64>
    <Float64 name="y" valueReference="3" causality="output" variability="continuous" description="2 * u">
      <Dimension valueReference="1"/>
    </Float64>
    <Float64 name="M" valueReference="4" causality="output" variability="continuous" description="M[i,j] = 10 i + j + time (1-based), row-major">
      <Dimension start="2"/>
      <Dimension start="3"/>
    </Float64>
    <Int32 name="idx" valueReference="5" causality="output" variability="discrete" description="idx[i] = i * counter (1-based)">
      <Dimension start="3"/>
    </Int32>
    <Float64 name="gains" valueReference="6" causality="parameter" variability="tunable" start="1 2 3" description="Gains of g_out">
      <Dimension start="3"/>
    </Float64>
    <Float64 name="g_out" valueReference="7" causality="output" variability="continuous" description="gains * time">
      <Dimension start="3"/>
    </Float64>
    <UInt32 name="counter" valueReference="8" causality="output" variability="discrete" description="Number of completed doSteps"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="3" dependencies="2"/>
    <Output valueReference="4" dependencies=""/>
    <Output valueReference="5" dependencies=""/>
    <Output valueReference="7" dependencies=""/>
    <Output valueReference="8" dependencies=""/>
    <InitialUnknown valueReference="3" dependencies="2"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="5" dependencies=""/>
    <InitialUnknown valueReference="7"/>
    <InitialUnknown valueReference="8" dependencies=""/>
  </ModelStructure>

</fmiModelDescription>
