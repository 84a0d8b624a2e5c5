<?xml version="1.0" encoding="UTF-8"?>
<!-- Overlap2: measures how many instances of the loaded library are inside doStep at once
     (a global counter, the kind of state that makes an FMU unsafe to step on two threads).
     Value reference = variable index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Overlap2"
  guid="{d1009f5e-a400-4f22-9380-53df7497910e}"
  description="Counts concurrent doStep calls across its instances"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="Overlap2"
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
    <!-- 2 --> <ScalarVariable name="u" valueReference="1" causality="input" variability="continuous" description="Rate of y"><Real start="0"/></ScalarVariable>
    <!-- 3 --> <ScalarVariable name="y" valueReference="2" causality="output" variability="continuous" description="Integral of u, exact for u held over a step"><Real/></ScalarVariable>
    <!-- 4 --> <ScalarVariable name="overlap" valueReference="3" causality="output" variability="discrete" description="Most instances of this library seen inside doStep at once"><Real/></ScalarVariable>
    <!-- 5 --> <ScalarVariable name="hold_us" valueReference="4" causality="parameter" variability="fixed" description="How long each doStep takes (microseconds)"><Real start="200"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3"/>
      <Unknown index="4"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
