<?xml version="1.0" encoding="UTF-8"?>
<!-- Plant FMU WMR: wheeled mobile robot with DC motors (DESIGN.md; paper eqs. (2)-(11), (26)).
     Value references: 0-21 parameters, 22-25 inputs, 26-34 outputs (see fmu.c). -->
<fmiModelDescription fmiVersion="2.0" modelName="WMR" guid="{5b0c6f1e-8d7a-4a52-9c1b-2f4e6d8a3c71}"
  description="Differential-drive wheeled mobile robot with DC motor actuators, fixed-step RK4"
  generationTool="wmr-cosim fmus/build.py" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="WMR" canHandleVariableCommunicationStepSize="true"
    canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true" providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="fmu.c"/>
      <File name="instance.c"/>
      <File name="model.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="rad/s"><BaseUnit rad="1" s="-1"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="A"><BaseUnit A="1"/></Unit>
    <Unit name="Ohm"><BaseUnit kg="1" m="2" s="-3" A="-2"/></Unit>
    <Unit name="H"><BaseUnit kg="1" m="2" s="-2" A="-2"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="N.m/V"><BaseUnit s="1" A="1"/></Unit>
    <Unit name="N.m.s/rad"><BaseUnit kg="1" m="2" s="-1" rad="-1"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="errors (always reported)"/>
    <Category name="logStatusWarning" description="warnings"/>
    <Category name="logCalls" description="every FMI call (only with debug logging on)"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.02"/>
  <ModelVariables>
    <!-- index 1 --><ScalarVariable name="r" valueReference="0" causality="parameter" variability="fixed" initial="exact" description="wheel radius">
      <Real unit="m" start="0.15"/>
    </ScalarVariable>
    <!-- index 2 --><ScalarVariable name="b" valueReference="1" causality="parameter" variability="fixed" initial="exact" description="half of the axle length">
      <Real unit="m" start="0.75"/>
    </ScalarVariable>
    <!-- index 3 --><ScalarVariable name="d" valueReference="2" causality="parameter" variability="fixed" initial="exact" description="distance from the wheel axle to the centre of mass">
      <Real unit="m" start="0.3"/>
    </ScalarVariable>
    <!-- index 4 --><ScalarVariable name="m_c" valueReference="3" causality="parameter" variability="fixed" initial="exact" description="platform mass without wheels and motors">
      <Real unit="kg" start="36"/>
    </ScalarVariable>
    <!-- index 5 --><ScalarVariable name="m_w" valueReference="4" causality="parameter" variability="fixed" initial="exact" description="mass of one wheel with its motor rotor">
      <Real unit="kg" start="1"/>
    </ScalarVariable>
    <!-- index 6 --><ScalarVariable name="I_c" valueReference="5" causality="parameter" variability="fixed" initial="exact" description="platform inertia about the vertical axis through the centre of mass">
      <Real unit="kg.m2" start="15.625"/>
    </ScalarVariable>
    <!-- index 7 --><ScalarVariable name="I_m" valueReference="6" causality="parameter" variability="fixed" initial="exact" description="inertia of one wheel with its rotor about a wheel diameter">
      <Real unit="kg.m2" start="0.0025"/>
    </ScalarVariable>
    <!-- index 8 --><ScalarVariable name="K1" valueReference="7" causality="parameter" variability="fixed" initial="exact" description="motor constant of eq. (6): tau = K1 u - K2 w">
      <Real unit="N.m/V" start="7.2"/>
    </ScalarVariable>
    <!-- index 9 --><ScalarVariable name="K2" valueReference="8" causality="parameter" variability="fixed" initial="exact" description="motor back-EMF constant of eq. (6)">
      <Real unit="N.m.s/rad" start="2.592"/>
    </ScalarVariable>
    <!-- index 10 --><ScalarVariable name="R_a" valueReference="9" causality="parameter" variability="fixed" initial="exact" description="armature resistance">
      <Real unit="Ohm" start="1.0"/>
    </ScalarVariable>
    <!-- index 11 --><ScalarVariable name="L_a" valueReference="10" causality="parameter" variability="fixed" initial="exact" description="armature inductance; 0 makes the motor currents algebraic">
      <Real unit="H" start="0"/>
    </ScalarVariable>
    <!-- index 12 --><ScalarVariable name="F_v_lin" valueReference="11" causality="parameter" variability="fixed" initial="exact" description="viscous friction on the linear velocity">
      <Real unit="N.s/m" start="0"/>
    </ScalarVariable>
    <!-- index 13 --><ScalarVariable name="F_c_lin" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="Coulomb friction on the linear velocity">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 14 --><ScalarVariable name="F_v_ang" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="viscous friction on the angular velocity">
      <Real unit="N.m.s/rad" start="0"/>
    </ScalarVariable>
    <!-- index 15 --><ScalarVariable name="F_c_ang" valueReference="14" causality="parameter" variability="fixed" initial="exact" description="Coulomb friction on the angular velocity">
      <Real unit="N.m" start="0"/>
    </ScalarVariable>
    <!-- index 16 --><ScalarVariable name="eps_sgn" valueReference="15" causality="parameter" variability="fixed" initial="exact" description="smoothing of sgn(s) as tanh(s/eps_sgn), in the unit of s">
      <Real start="0.001"/>
    </ScalarVariable>
    <!-- index 17 --><ScalarVariable name="x0" valueReference="16" causality="parameter" variability="fixed" initial="exact" description="initial x position">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 18 --><ScalarVariable name="y0" valueReference="17" causality="parameter" variability="fixed" initial="exact" description="initial y position">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 19 --><ScalarVariable name="theta0" valueReference="18" causality="parameter" variability="fixed" initial="exact" description="initial heading">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- index 20 --><ScalarVariable name="v0" valueReference="19" causality="parameter" variability="fixed" initial="exact" description="initial linear velocity">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 21 --><ScalarVariable name="omega0" valueReference="20" causality="parameter" variability="fixed" initial="exact" description="initial angular velocity">
      <Real unit="rad/s" start="0"/>
    </ScalarVariable>
    <!-- index 22 --><ScalarVariable name="h_max" valueReference="21" causality="parameter" variability="fixed" initial="exact" description="largest internal RK4 step; each doStep uses ceil(h/h_max) equal substeps">
      <Real unit="s" start="0.001"/>
    </ScalarVariable>
    <!-- index 23 --><ScalarVariable name="u_r" valueReference="22" causality="input" variability="continuous" description="right motor voltage">
      <Real unit="V" start="0"/>
    </ScalarVariable>
    <!-- index 24 --><ScalarVariable name="u_l" valueReference="23" causality="input" variability="continuous" description="left motor voltage">
      <Real unit="V" start="0"/>
    </ScalarVariable>
    <!-- index 25 --><ScalarVariable name="tau_d_v" valueReference="24" causality="input" variability="continuous" description="disturbance force on the linear motion, eq. (10)">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 26 --><ScalarVariable name="tau_d_w" valueReference="25" causality="input" variability="continuous" description="disturbance torque on the rotation, eq. (10)">
      <Real unit="N.m" start="0"/>
    </ScalarVariable>
    <!-- index 27 --><ScalarVariable name="x" valueReference="26" causality="output" variability="continuous" initial="calculated" description="x position of the axle centre">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 28 --><ScalarVariable name="y" valueReference="27" causality="output" variability="continuous" initial="calculated" description="y position of the axle centre">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 29 --><ScalarVariable name="theta" valueReference="28" causality="output" variability="continuous" initial="calculated" description="heading">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 30 --><ScalarVariable name="v" valueReference="29" causality="output" variability="continuous" initial="calculated" description="linear velocity">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 31 --><ScalarVariable name="omega" valueReference="30" causality="output" variability="continuous" initial="calculated" description="angular velocity">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 32 --><ScalarVariable name="i_r" valueReference="31" causality="output" variability="continuous" initial="calculated" description="right motor current">
      <Real unit="A"/>
    </ScalarVariable>
    <!-- index 33 --><ScalarVariable name="i_l" valueReference="32" causality="output" variability="continuous" initial="calculated" description="left motor current">
      <Real unit="A"/>
    </ScalarVariable>
    <!-- index 34 --><ScalarVariable name="w_r" valueReference="33" causality="output" variability="continuous" initial="calculated" description="right wheel angular speed">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 35 --><ScalarVariable name="w_l" valueReference="34" causality="output" variability="continuous" initial="calculated" description="left wheel angular speed">
      <Real unit="rad/s"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="27" dependencies=""/>
      <Unknown index="28" dependencies=""/>
      <Unknown index="29" dependencies=""/>
      <Unknown index="30" dependencies=""/>
      <Unknown index="31" dependencies=""/>
      <Unknown index="32" dependencies="23"/> <!-- direct feedthrough when L_a = 0 -->
      <Unknown index="33" dependencies="24"/> <!-- direct feedthrough when L_a = 0 -->
      <Unknown index="34" dependencies=""/>
      <Unknown index="35" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="27"/>
      <Unknown index="28"/>
      <Unknown index="29"/>
      <Unknown index="30"/>
      <Unknown index="31"/>
      <Unknown index="32"/>
      <Unknown index="33"/>
      <Unknown index="34"/>
      <Unknown index="35"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
