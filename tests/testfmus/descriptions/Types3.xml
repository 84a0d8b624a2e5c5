<?xml version="1.0" encoding="UTF-8"?>
<!-- Types3: an input and an output of each FMI 3 type with direct feedthrough: y = u for the
     numeric types, y_bool = not u_bool, y_str = u_str, y_enum = u_enum; counter counts doSteps;
     blob is a Binary parameter and blob_size its length. -->
<fmiModelDescription
  fmiVersion="3.0"
  modelName="Types3"
  instantiationToken="{21299e2f-98a5-4090-98e0-492008e28f57}"
  description="Every FMI 3 type through direct feedthrough, and a Binary parameter"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat">

  <CoSimulation
    modelIdentifier="Types3"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true"
    canSerializeFMUState="true"/>

  <TypeDefinitions>
    <EnumerationType name="Color" description="A small enumeration">
      <Item name="red" value="1" description="Red"/>
      <Item name="green" value="2" description="Green"/>
      <Item name="blue" value="3" description="Blue"/>
    </EnumerationType>
  </TypeDefinitions>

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
    <Float32 name="u_f32" valueReference="1" causality="input" variability="continuous" start="0" description="Float32 input"/>
    <Float32 name="y_f32" valueReference="2" causality="output" variability="continuous" description="u_f32"/>
    <Float64 name="u_f64" valueReference="3" causality="input" variability="continuous" start="0" description="Float64 input"/>
    <Float64 name="y_f64" valueReference="4" causality="output" variability="continuous" description="u_f64"/>
    <Int8 name="u_i8" valueReference="5" causality="input" variability="discrete" start="0" description="Int8 input"/>
    <Int8 name="y_i8" valueReference="6" causality="output" variability="discrete" description="u_i8"/>
    <UInt8 name="u_u8" valueReference="7" causality="input" variability="discrete" start="0" description="UInt8 input"/>
    <UInt8 name="y_u8" valueReference="8" causality="output" variability="discrete" description="u_u8"/>
    <Int16 name="u_i16" valueReference="9" causality="input" variability="discrete" start="0" description="Int16 input"/>
    <Int16 name="y_i16" valueReference="10" causality="output" variability="discrete" description="u_i16"/>
    <UInt16 name="u_u16" valueReference="11" causality="input" variability="discrete" start="0" description="UInt16 input"/>
    <UInt16 name="y_u16" valueReference="12" causality="output" variability="discrete" description="u_u16"/>
    <Int32 name="u_i32" valueReference="13" causality="input" variability="discrete" start="0" description="Int32 input"/>
    <Int32 name="y_i32" valueReference="14" causality="output" variability="discrete" description="u_i32"/>
    <UInt32 name="u_u32" valueReference="15" causality="input" variability="discrete" start="0" description="UInt32 input"/>
    <UInt32 name="y_u32" valueReference="16" causality="output" variability="discrete" description="u_u32"/>
    <Int64 name="u_i64" valueReference="17" causality="input" variability="discrete" start="0" description="Int64 input"/>
    <Int64 name="y_i64" valueReference="18" causality="output" variability="discrete" description="u_i64"/>
    <UInt64 name="u_u64" valueReference="19" causality="input" variability="discrete" start="0" description="UInt64 input"/>
    <UInt64 name="y_u64" valueReference="20" causality="output" variability="discrete" description="u_u64"/>
    <Boolean name="u_bool" valueReference="21" causality="input" variability="discrete" start="false" description="Boolean input"/>
    <Boolean name="y_bool" valueReference="22" causality="output" variability="discrete" description="not u_bool"/>
    <String name="u_str" valueReference="23" causality="input" variability="discrete" description="String input (at most 255 bytes)"><Start value=""/></String>
    <String name="y_str" valueReference="24" causality="output" variability="discrete" description="u_str"/>
    <Enumeration name="u_enum" valueReference="25" declaredType="Color" causality="input" variability="discrete" start="1" description="Enumeration input (read and written as Int64)"/>
    <Enumeration name="y_enum" valueReference="26" declaredType="Color" causality="output" variability="discrete" description="u_enum"/>
    <UInt32 name="counter" valueReference="27" causality="output" variability="discrete" description="Number of completed doSteps"/>
    <Binary name="blob" valueReference="28" causality="parameter" variability="fixed" maxSize="256" description="A Binary parameter (at most 256 bytes)"><Start value="DEADBEEF"/></Binary>
    <UInt32 name="blob_size" valueReference="29" causality="output" variability="discrete" description="Length of blob in bytes"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="2" dependencies="1"/>
    <Output valueReference="4" dependencies="3"/>
    <Output valueReference="6" dependencies="5"/>
    <Output valueReference="8" dependencies="7"/>
    <Output valueReference="10" dependencies="9"/>
    <Output valueReference="12" dependencies="11"/>
    <Output valueReference="14" dependencies="13"/>
    <Output valueReference="16" dependencies="15"/>
    <Output valueReference="18" dependencies="17"/>
    <Output valueReference="20" dependencies="19"/>
    <Output valueReference="22" dependencies="21"/>
    <Output valueReference="24" dependencies="23"/>
    <Output valueReference="26" dependencies="25"/>
    <Output valueReference="27" dependencies=""/>
    <Output valueReference="29" dependencies=""/>
    <InitialUnknown valueReference="2" dependencies="1"/>
    <InitialUnknown valueReference="4" dependencies="3"/>
    <InitialUnknown valueReference="6" dependencies="5"/>
    <InitialUnknown valueReference="8" dependencies="7"/>
    <InitialUnknown valueReference="10" dependencies="9"/>
    <InitialUnknown valueReference="12" dependencies="11"/>
    <InitialUnknown valueReference="14" dependencies="13"/>
    <InitialUnknown valueReference="16" dependencies="15"/>
    <InitialUnknown valueReference="18" dependencies="17"/>
    <InitialUnknown valueReference="20" dependencies="19"/>
    <InitialUnknown valueReference="22" dependencies="21"/>
    <InitialUnknown valueReference="24" dependencies="23"/>
    <InitialUnknown valueReference="26" dependencies="25"/>
    <InitialUnknown valueReference="27" dependencies=""/>
    <InitialUnknown valueReference="29" dependencies="28"/>
  </ModelStructure>

</fmiModelDescription>
