<?xml version="1.0" encoding="UTF-8"?>
<!-- Interface of the C velocity observer (coopfmu_c_velocity_observer.c), written by hand like any third-party
     FMU's.  Variable names, units, causalities and output dependencies are those of CoopfmuVelocityObserver.fmu
     (tests/test_c_observer.py checks it), so an SSP component can switch between the two by its source alone. -->
<fmiModelDescription fmiVersion="2.0" modelName="CoopfmuCVelocityObserver" guid="{5b0d7c3e-8f2a-4c1e-9b7d-c0b5e0000001}"
    description="Velocity observer of one arm in C (held-innovation ZOH discretization)" author="coopfmu"
    generationTool="hand-written" variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="CoopfmuCVelocityObserver" canHandleVariableCommunicationStepSize="false"
      canGetAndSetFMUstate="false" canSerializeFMUstate="false" canNotUseMemoryManagementFunctions="true"/>
  <UnitDefinitions>
    <Unit name="1/s"><BaseUnit s="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="rad/s"><BaseUnit rad="1" s="-1"/></Unit>
    <Unit name="rad/s2"><BaseUnit rad="1" s="-2"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="Log messages with fmi2Error status."/>
  </LogCategories>
  <DefaultExperiment startTime="0" stepSize="0.009"/>
  <ModelVariables>
    <ScalarVariable name="Lambda_z_per_s" valueReference="0" description="observer gain Lambda_z" causality="parameter" variability="fixed">
      <Real start="20" unit="1/s"/>
    </ScalarVariable>
    <ScalarVariable name="k_d_per_s" valueReference="1" description="observer gain k_d" causality="parameter" variability="fixed">
      <Real start="80" unit="1/s"/>
    </ScalarVariable>
    <ScalarVariable name="sample_time_s" valueReference="2" description="sample time h: the only communication step accepted" causality="parameter" variability="fixed">
      <Real start="0.009" unit="s"/>
    </ScalarVariable>
    <ScalarVariable name="qhat_start_rad[1]" valueReference="3" description="initial estimate of joint 1" causality="parameter" variability="fixed">
      <Real start="0" unit="rad"/>
    </ScalarVariable>
    <ScalarVariable name="qhat_start_rad[2]" valueReference="4" description="initial estimate of joint 2" causality="parameter" variability="fixed">
      <Real start="0" unit="rad"/>
    </ScalarVariable>
    <ScalarVariable name="qhat_start_rad[3]" valueReference="5" description="initial estimate of joint 3" causality="parameter" variability="fixed">
      <Real start="0" unit="rad"/>
    </ScalarVariable>
    <ScalarVariable name="q[1]" valueReference="6" description="encoder reading of joint 1" causality="input">
      <Real start="0" unit="rad"/>
    </ScalarVariable>
    <ScalarVariable name="q[2]" valueReference="7" description="encoder reading of joint 2" causality="input">
      <Real start="0" unit="rad"/>
    </ScalarVariable>
    <ScalarVariable name="q[3]" valueReference="8" description="encoder reading of joint 3" causality="input">
      <Real start="0" unit="rad"/>
    </ScalarVariable>
    <ScalarVariable name="qrdd[1]" valueReference="9" description="nominal acceleration of joint 1" causality="input">
      <Real start="0" unit="rad/s2"/>
    </ScalarVariable>
    <ScalarVariable name="qrdd[2]" valueReference="10" description="nominal acceleration of joint 2" causality="input">
      <Real start="0" unit="rad/s2"/>
    </ScalarVariable>
    <ScalarVariable name="qrdd[3]" valueReference="11" description="nominal acceleration of joint 3" causality="input">
      <Real start="0" unit="rad/s2"/>
    </ScalarVariable>
    <ScalarVariable name="qhat[1]" valueReference="12" description="estimated angle of joint 1" causality="output" variability="discrete" initial="exact">
      <Real start="0" unit="rad"/>
    </ScalarVariable>
    <ScalarVariable name="qhat[2]" valueReference="13" description="estimated angle of joint 2" causality="output" variability="discrete" initial="exact">
      <Real start="0" unit="rad"/>
    </ScalarVariable>
    <ScalarVariable name="qhat[3]" valueReference="14" description="estimated angle of joint 3" causality="output" variability="discrete" initial="exact">
      <Real start="0" unit="rad"/>
    </ScalarVariable>
    <ScalarVariable name="qhatdot[1]" valueReference="15" description="estimated velocity of joint 1" causality="output" variability="discrete" initial="exact">
      <Real start="0" unit="rad/s"/>
    </ScalarVariable>
    <ScalarVariable name="qhatdot[2]" valueReference="16" description="estimated velocity of joint 2" causality="output" variability="discrete" initial="exact">
      <Real start="0" unit="rad/s"/>
    </ScalarVariable>
    <ScalarVariable name="qhatdot[3]" valueReference="17" description="estimated velocity of joint 3" causality="output" variability="discrete" initial="exact">
      <Real start="0" unit="rad/s"/>
    </ScalarVariable>
    <ScalarVariable name="qodot[1]" valueReference="18" description="control velocity q_o_dot of joint 1" causality="output" variability="discrete" initial="exact">
      <Real start="0" unit="rad/s"/>
    </ScalarVariable>
    <ScalarVariable name="qodot[2]" valueReference="19" description="control velocity q_o_dot of joint 2" causality="output" variability="discrete" initial="exact">
      <Real start="0" unit="rad/s"/>
    </ScalarVariable>
    <ScalarVariable name="qodot[3]" valueReference="20" description="control velocity q_o_dot of joint 3" causality="output" variability="discrete" initial="exact">
      <Real start="0" unit="rad/s"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="13" dependencies=""/>
      <Unknown index="14" dependencies=""/>
      <Unknown index="15" dependencies=""/>
      <Unknown index="16" dependencies="7 8 9"/>
      <Unknown index="17" dependencies="7 8 9"/>
      <Unknown index="18" dependencies="7 8 9"/>
      <Unknown index="19" dependencies="7 8 9"/>
      <Unknown index="20" dependencies="7 8 9"/>
      <Unknown index="21" dependencies="7 8 9"/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
