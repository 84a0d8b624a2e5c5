<?xml version="1.0" encoding="UTF-8"?>
<!-- Plant FMU WMR3: the FMI 3.0 co-simulation build of the plant WMR (DESIGN.md; paper eqs.
     (2)-(11), (26)). Same equations (fmus/wmr/model.c), variable names, causalities, start
     values and units as the FMI 2.0 WMR. Value references: 0-21 parameters, 22-25 inputs,
     26-34 outputs, 35 the independent variable time (see fmu3.c). -->
<fmiModelDescription fmiVersion="3.0" modelName="WMR3"
  instantiationToken="{8e2d4b7a-3f61-4c09-a5d8-71b0c9e2f463}"
  description="Differential-drive wheeled mobile robot with DC motor actuators, fixed-step RK4 (FMI 3.0 build of WMR)"
  generationTool="wmr-cosim fmus/build.py" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="WMR3" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true" canSerializeFMUState="true" providesDirectionalDerivatives="false"
    providesAdjointDerivatives="false" canBeInstantiatedOnlyOncePerProcess="false"
    maxOutputDerivativeOrder="0" hasEventMode="false" providesIntermediateUpdate="false"
    mightReturnEarlyFromDoStep="false" canReturnEarlyAfterIntermediateUpdate="false"/>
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
    <!-- FMI 3.0 requires exactly one independent variable; value reference 35 keeps the others
         equal to those of WMR. -->
    <Float64 name="time" valueReference="35" causality="independent" variability="continuous" unit="s" description="simulation time"/>
    <Float64 name="r" valueReference="0" causality="parameter" variability="fixed" initial="exact" unit="m" start="0.15" description="wheel radius"/>
    <Float64 name="b" valueReference="1" causality="parameter" variability="fixed" initial="exact" unit="m" start="0.75" description="half of the axle length"/>
    <Float64 name="d" valueReference="2" causality="parameter" variability="fixed" initial="exact" unit="m" start="0.3" description="distance from the wheel axle to the centre of mass"/>
    <Float64 name="m_c" valueReference="3" causality="parameter" variability="fixed" initial="exact" unit="kg" start="36" description="platform mass without wheels and motors"/>
    <Float64 name="m_w" valueReference="4" causality="parameter" variability="fixed" initial="exact" unit="kg" start="1" description="mass of one wheel with its motor rotor"/>
    <Float64 name="I_c" valueReference="5" causality="parameter" variability="fixed" initial="exact" unit="kg.m2" start="15.625" description="platform inertia about the vertical axis through the centre of mass"/>
    <Float64 name="I_m" valueReference="6" causality="parameter" variability="fixed" initial="exact" unit="kg.m2" start="0.0025" description="inertia of one wheel with its rotor about a wheel diameter"/>
    <Float64 name="K1" valueReference="7" causality="parameter" variability="fixed" initial="exact" unit="N.m/V" start="7.2" description="motor constant of eq. (6): tau = K1 u - K2 w"/>
    <Float64 name="K2" valueReference="8" causality="parameter" variability="fixed" initial="exact" unit="N.m.s/rad" start="2.592" description="motor back-EMF constant of eq. (6)"/>
    <Float64 name="R_a" valueReference="9" causality="parameter" variability="fixed" initial="exact" unit="Ohm" start="1.0" description="armature resistance"/>
    <Float64 name="L_a" valueReference="10" causality="parameter" variability="fixed" initial="exact" unit="H" start="0" description="armature inductance; 0 makes the motor currents algebraic"/>
    <Float64 name="F_v_lin" valueReference="11" causality="parameter" variability="fixed" initial="exact" unit="N.s/m" start="0" description="viscous friction on the linear velocity"/>
    <Float64 name="F_c_lin" valueReference="12" causality="parameter" variability="fixed" initial="exact" unit="N" start="0" description="Coulomb friction on the linear velocity"/>
    <Float64 name="F_v_ang" valueReference="13" causality="parameter" variability="fixed" initial="exact" unit="N.m.s/rad" start="0" description="viscous friction on the angular velocity"/>
    <Float64 name="F_c_ang" valueReference="14" causality="parameter" variability="fixed" initial="exact" unit="N.m" start="0" description="Coulomb friction on the angular velocity"/>
    <Float64 name="eps_sgn" valueReference="15" causality="parameter" variability="fixed" initial="exact" start="0.001" description="smoothing of sgn(s) as tanh(s/eps_sgn), in the unit of s"/>
    <Float64 name="x0" valueReference="16" causality="parameter" variability="fixed" initial="exact" unit="m" start="0" description="initial x position"/>
    <Float64 name="y0" valueReference="17" causality="parameter" variability="fixed" initial="exact" unit="m" start="0" description="initial y position"/>
    <Float64 name="theta0" valueReference="18" causality="parameter" variability="fixed" initial="exact" unit="rad" start="0" description="initial heading"/>
    <Float64 name="v0" valueReference="19" causality="parameter" variability="fixed" initial="exact" unit="m/s" start="0" description="initial linear velocity"/>
    <Float64 name="omega0" valueReference="20" causality="parameter" variability="fixed" initial="exact" unit="rad/s" start="0" description="initial angular velocity"/>
    <Float64 name="h_max" valueReference="21" causality="parameter" variability="fixed" initial="exact" unit="s" start="0.001" description="largest internal RK4 step; each doStep uses ceil(h/h_max) equal substeps"/>
    <Float64 name="u_r" valueReference="22" causality="input" variability="continuous" unit="V" start="0" description="right motor voltage"/>
    <Float64 name="u_l" valueReference="23" causality="input" variability="continuous" unit="V" start="0" description="left motor voltage"/>
    <Float64 name="tau_d_v" valueReference="24" causality="input" variability="continuous" unit="N" start="0" description="disturbance force on the linear motion, eq. (10)"/>
    <Float64 name="tau_d_w" valueReference="25" causality="input" variability="continuous" unit="N.m" start="0" description="disturbance torque on the rotation, eq. (10)"/>
    <Float64 name="x" valueReference="26" causality="output" variability="continuous" initial="calculated" unit="m" description="x position of the axle centre"/>
    <Float64 name="y" valueReference="27" causality="output" variability="continuous" initial="calculated" unit="m" description="y position of the axle centre"/>
    <Float64 name="theta" valueReference="28" causality="output" variability="continuous" initial="calculated" unit="rad" description="heading"/>
    <Float64 name="v" valueReference="29" causality="output" variability="continuous" initial="calculated" unit="m/s" description="linear velocity"/>
    <Float64 name="omega" valueReference="30" causality="output" variability="continuous" initial="calculated" unit="rad/s" description="angular velocity"/>
    <Float64 name="i_r" valueReference="31" causality="output" variability="continuous" initial="calculated" unit="A" description="right motor current"/>
    <Float64 name="i_l" valueReference="32" causality="output" variability="continuous" initial="calculated" unit="A" description="left motor current"/>
    <Float64 name="w_r" valueReference="33" causality="output" variability="continuous" initial="calculated" unit="rad/s" description="right wheel angular speed"/>
    <Float64 name="w_l" valueReference="34" causality="output" variability="continuous" initial="calculated" unit="rad/s" description="left wheel angular speed"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="26" dependencies=""/>
    <Output valueReference="27" dependencies=""/>
    <Output valueReference="28" dependencies=""/>
    <Output valueReference="29" dependencies=""/>
    <Output valueReference="30" dependencies=""/>
    <Output valueReference="31" dependencies="22"/>  <!-- direct feedthrough when L_a = 0 -->
    <Output valueReference="32" dependencies="23"/>  <!-- direct feedthrough when L_a = 0 -->
    <Output valueReference="33" dependencies=""/>
    <Output valueReference="34" dependencies=""/>
    <InitialUnknown valueReference="26"/>
    <InitialUnknown valueReference="27"/>
    <InitialUnknown valueReference="28"/>
    <InitialUnknown valueReference="29"/>
    <InitialUnknown valueReference="30"/>
    <InitialUnknown valueReference="31"/>
    <InitialUnknown valueReference="32"/>
    <InitialUnknown valueReference="33"/>
    <InitialUnknown valueReference="34"/>
  </ModelStructure>
</fmiModelDescription>
