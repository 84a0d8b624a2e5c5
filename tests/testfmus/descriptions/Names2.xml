<?xml version="1.0" encoding="UTF-8"?>
<!-- Names2: structured naming convention with odd but legal names. The name of variable 7 is
     the 12 characters 'say \"hi\"' (a q-name may hold a double quote only as the escape \");
     in XML the quotes are written &quot;. Value reference = variable index - 1. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Names2"
  guid="{7248f600-684c-4852-8f8e-07bf83fbd00d}"
  description="Odd but legal structured variable names"
  generationTool="wmr-cosim test FMU kit"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="Names2"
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
    <!-- 2 --> <ScalarVariable name="pos[1,1]" valueReference="1" causality="output" variability="continuous" description="11 + time"><Real/></ScalarVariable>
    <!-- 3 --> <ScalarVariable name="pos[1,2]" valueReference="2" causality="output" variability="continuous" description="12 + time"><Real/></ScalarVariable>
    <!-- 4 --> <ScalarVariable name="pos[2,1]" valueReference="3" causality="output" variability="continuous" description="21 + time"><Real/></ScalarVariable>
    <!-- 5 --> <ScalarVariable name="pos[2,2]" valueReference="4" causality="output" variability="continuous" description="22 + time"><Real/></ScalarVariable>
    <!-- 6 --> <ScalarVariable name="'x,y'" valueReference="5" causality="output" variability="constant" initial="exact" description="A constant, 42 (a q-name with a comma)"><Real start="42"/></ScalarVariable>
    <!-- 7 --> <ScalarVariable name="'say \&quot;hi\&quot;'" valueReference="6" causality="output" variability="continuous" description="2 * time (a q-name with escaped double quotes)"><Real/></ScalarVariable>
    <!-- 8 --> <ScalarVariable name="u" valueReference="7" causality="input" variability="continuous" description="Input"><Real start="0"/></ScalarVariable>
    <!-- 9 --> <ScalarVariable name="'u copy'" valueReference="8" causality="output" variability="continuous" description="u (a q-name with a space)"><Real/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies=""/>
      <Unknown index="9" dependencies="8"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2"/>
      <Unknown index="3"/>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="7"/>
      <Unknown index="9" dependencies="8"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
