<?xml version="1.0" encoding="UTF-8"?>
<!-- Faults2: the first doStep that starts at t >= fault_time does what mode says (0 none,
     1 segfault, 2 abort, 3 exit(0), 4 hang, 5 fmi2Error, 6 exit(3), 7 write into others' descriptors, 8 SIGTERM the parent, 9 start a process, 10 trickle a reply,
     11 announce a 1 GiB reply, 12 a reply of junk; with $WMR_TEST_FAULT_IN_INSTANTIATE, instantiate
     does that mode); the library constructor
     appends a line to $WMR_TEST_CONSTRUCTOR_MARKER when loaded. Run it in a child process.
     Value reference = variable index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Faults2"
  guid="{c441ac1c-a92d-4b26-9827-7aca516c3ae4}"
  description="Crashes, aborts, exits, hangs or fails on purpose at fault_time"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="Faults2"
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

  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>

  <ModelVariables>
    <!-- 1 --> <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time"><Real/></ScalarVariable>
    <!-- 2 --> <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" description="The time"><Real/></ScalarVariable>
    <!-- 3 --> <ScalarVariable name="mode" valueReference="2" causality="parameter" variability="fixed" description="0 none, 1 segfault, 2 abort, 3 exit(0), 4 hang, 5 fmi2Error, 6 exit(3), 7 write into others' descriptors, 8 SIGTERM the parent, 9 start a process, 10 trickle a reply, 11 announce a 1 GiB reply, 12 a reply of junk"><Integer start="0" min="0" max="12"/></ScalarVariable>
    <!-- 4 --> <ScalarVariable name="fault_time" valueReference="3" causality="parameter" variability="fixed" description="The first doStep starting at or after this time does the fault"><Real start="0.5"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
