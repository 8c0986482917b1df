<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Roberts" instantiationToken="{1224fe25-96ee-4c38-9a96-a4eee4f7ad0f}"
  description="Robertson's stiff chemical kinetics, three states, with directional derivatives and two state events"
  generationTool="battery-cosim test FMUs" variableNamingConvention="structured">
  <ModelExchange modelIdentifier="Roberts" providesDirectionalDerivatives="true"/>
  <CoSimulation modelIdentifier="Roberts" canHandleVariableCommunicationStepSize="true"
    providesDirectionalDerivatives="true"/>
  <UnitDefinitions>
    <Unit name="1/s"><BaseUnit s="-1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="1e-5" stopTime="1e8"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="y1" valueReference="1" causality="output" variability="continuous" initial="exact" start="1"/>
    <Float64 name="der(y1)" valueReference="2" causality="local" variability="continuous" initial="calculated" derivative="1"/>
    <Float64 name="y2" valueReference="3" causality="output" variability="continuous" initial="exact" start="0"/>
    <Float64 name="der(y2)" valueReference="4" causality="local" variability="continuous" initial="calculated" derivative="3"/>
    <Float64 name="y3" valueReference="5" causality="output" variability="continuous" initial="exact" start="0"/>
    <Float64 name="der(y3)" valueReference="6" causality="local" variability="continuous" initial="calculated" derivative="5"/>
    <Float64 name="k1" valueReference="7" causality="parameter" variability="fixed" start="0.04" unit="1/s"/>
    <Float64 name="k2" valueReference="8" causality="parameter" variability="fixed" start="3e7" unit="1/s"/>
    <Float64 name="k3" valueReference="9" causality="parameter" variability="fixed" start="1e4" unit="1/s"/>
    <Float64 name="y1_mark" valueReference="10" causality="parameter" variability="fixed" start="0.5" description="event: y1 falls through it"/>
    <Float64 name="y3_mark" valueReference="11" causality="parameter" variability="fixed" start="0.99" description="event: y3 rises through it"/>
    <Int32 name="marks" valueReference="12" causality="output" variability="discrete" initial="calculated" description="marks passed"/>
    <Float64 name="z_y1" valueReference="13" causality="local" variability="continuous" initial="calculated"/>
    <Float64 name="z_y3" valueReference="14" causality="local" variability="continuous" initial="calculated"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1" dependencies="1"/>
    <Output valueReference="3" dependencies="3"/>
    <Output valueReference="5" dependencies="5"/>
    <Output valueReference="12" dependencies=""/>
    <ContinuousStateDerivative valueReference="2" dependencies="1 3 5"/>
    <ContinuousStateDerivative valueReference="4" dependencies="1 3 5"/>
    <ContinuousStateDerivative valueReference="6" dependencies="3"/>
    <InitialUnknown valueReference="2"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="6"/>
    <InitialUnknown valueReference="12"/>
    <EventIndicator valueReference="13"/>
    <EventIndicator valueReference="14"/>
  </ModelStructure>
</fmiModelDescription>
