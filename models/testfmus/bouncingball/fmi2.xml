<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="BouncingBall" guid="{493e2b68-77f7-4a3c-9a36-cf4abb5c48ef}"
  description="A ball falling under gravity and rebounding with restitution e until it rests (state events)"
  generationTool="battery-cosim test FMUs" variableNamingConvention="structured" numberOfEventIndicators="1">
  <ModelExchange modelIdentifier="BouncingBall" canNotUseMemoryManagementFunctions="true"/>
  <CoSimulation modelIdentifier="BouncingBall" canHandleVariableCommunicationStepSize="true"
    canNotUseMemoryManagementFunctions="true"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="4" stepSize="0.01"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="h" valueReference="1" causality="output" variability="continuous" initial="exact" description="height above the ground"><Real unit="m" start="1"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="der(h)" valueReference="2" causality="local" variability="continuous" initial="calculated"><Real unit="m/s" derivative="1"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="v" valueReference="3" causality="output" variability="continuous" initial="exact" description="velocity, upwards positive"><Real unit="m/s" start="0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="der(v)" valueReference="4" causality="local" variability="continuous" initial="calculated"><Real unit="m/s2" derivative="3"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="g" valueReference="5" causality="parameter" variability="fixed" description="acceleration of gravity"><Real unit="m/s2" start="-9.81"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="e" valueReference="6" causality="parameter" variability="fixed" description="coefficient of restitution"><Real start="0.8" min="0" max="1"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="v_min" valueReference="7" causality="parameter" variability="fixed" description="slowest rebound; below it the ball rests"><Real unit="m/s" start="0.5" min="0"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="bounces" valueReference="8" causality="output" variability="discrete" initial="calculated" description="impacts so far"><Integer/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies="1"/>
      <Unknown index="3" dependencies="3"/>
      <Unknown index="8" dependencies=""/>
    </Outputs>
    <Derivatives>
      <Unknown index="2" dependencies="3"/>
      <Unknown index="4" dependencies=""/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="2"/>
      <Unknown index="4"/>
      <Unknown index="8"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
