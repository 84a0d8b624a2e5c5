<?xml version="1.0" encoding="UTF-8"?>
<!-- Faults3: the first fmi3DoStep that starts at t >= fault_time does what mode says (0 none,
     1 segfault, 2 abort, 3 exit(0), 4 hang, 5 fmi3Error, 6 exit(3), 7 write into others' descriptors, 8 SIGTERM the parent, 9 start a process, 10 trickle a reply,
     11 announce a 1 GiB reply, 12 a reply of junk; with $WMR_TEST_FAULT_IN_INSTANTIATE, instantiate
     does that mode); the library constructor
     appends a line to $WMR_TEST_CONSTRUCTOR_MARKER when loaded. Run it in a child process. -->
<fmiModelDescription
  fmiVersion="3.0"
  modelName="Faults3"
  instantiationToken="{58fd8188-1a44-4f50-9e13-eb1c2027d441}"
  description="Crashes, aborts, exits, hangs or fails on purpose at fault_time"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat">

  <CoSimulation
    modelIdentifier="Faults3"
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
    <Float64 name="y" valueReference="1" causality="output" variability="continuous" description="The time"/>
    <Int32 name="mode" valueReference="2" causality="parameter" variability="fixed" start="0" min="0" max="12" description="0 none, 1 segfault, 2 abort, 3 exit(0), 4 hang, 5 fmi3Error, 6 exit(3), 7 write into others' descriptors, 8 SIGTERM the parent, 9 start a process, 10 trickle a reply, 11 announce a 1 GiB reply, 12 a reply of junk"/>
    <Float64 name="fault_time" valueReference="3" causality="parameter" variability="fixed" start="0.5" description="The first doStep starting at or after this time does the fault"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="1" dependencies=""/>
    <InitialUnknown valueReference="1"/>
  </ModelStructure>

</fmiModelDescription>
