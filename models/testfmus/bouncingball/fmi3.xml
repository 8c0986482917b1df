<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="BouncingBall" instantiationToken="{56d05872-e461-4aab-be2b-6941322e57ef}"
  description="A ball falling under gravity and rebounding with restitution e until it rests (state events)"
  generationTool="battery-cosim test FMUs" variableNamingConvention="structured">
  <ModelExchange modelIdentifier="BouncingBall"/>
  <CoSimulation modelIdentifier="BouncingBall" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="4" stepSize="0.01"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="h" valueReference="1" causality="output" variability="continuous" initial="exact" start="1" unit="m" description="height above the ground"/>
    <Float64 name="der(h)" valueReference="2" causality="local" variability="continuous" initial="calculated" derivative="1" unit="m/s"/>
    <Float64 name="v" valueReference="3" causality="output" variability="continuous" initial="exact" start="0" unit="m/s" description="velocity, upwards positive"/>
    <Float64 name="der(v)" valueReference="4" causality="local" variability="continuous" initial="calculated" derivative="3" unit="m/s2"/>
    <Float64 name="g" valueReference="5" causality="parameter" variability="fixed" start="-9.81" unit="m/s2" description="acceleration of gravity"/>
    <Float64 name="e" valueReference="6" causality="parameter" variability="fixed" start="0.8" min="0" max="1" description="coefficient of restitution"/>
    <Float64 name="v_min" valueReference="7" causality="parameter" variability="fixed" start="0.5" min="0" unit="m/s" description="slowest rebound; below it the ball rests"/>
    <Int32 name="bounces" valueReference="8" causality="output" variability="discrete" initial="calculated" description="impacts so far"/>
    <Float64 name="z_ground" valueReference="9" causality="local" variability="continuous" initial="calculated" unit="m" description="event indicator: the height while falling"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1" dependencies="1"/>
    <Output valueReference="3" dependencies="3"/>
    <Output valueReference="8" dependencies=""/>
    <ContinuousStateDerivative valueReference="2" dependencies="3"/>
    <ContinuousStateDerivative valueReference="4" dependencies=""/>
    <InitialUnknown valueReference="2"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="8"/>
    <EventIndicator valueReference="9"/>
  </ModelStructure>
</fmiModelDescription>
