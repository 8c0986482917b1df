<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="StateSpace" instantiationToken="{b44fcc84-3539-46a6-8f58-72dd086dd58c}"
  description="x' = A x + B u, y = C x + D u: array variables whose dimensions are structural parameters"
  generationTool="battery-cosim test FMUs" variableNamingConvention="structured">
  <ModelExchange modelIdentifier="StateSpace"/>
  <CoSimulation modelIdentifier="StateSpace" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.02"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <UInt64 name="nx" valueReference="1" causality="structuralParameter" variability="fixed" start="2" description="number of states"/>
    <UInt64 name="nu" valueReference="2" causality="structuralParameter" variability="fixed" start="3" description="number of inputs"/>
    <UInt64 name="ny" valueReference="3" causality="structuralParameter" variability="fixed" start="3" description="number of outputs"/>
    <Float64 name="A" valueReference="4" causality="parameter" variability="fixed" start="-0.5 2 -2 -0.5">
      <Dimension valueReference="1"/><Dimension valueReference="1"/>
    </Float64>
    <Float64 name="B" valueReference="5" causality="parameter" variability="fixed" start="1 0 0.5 0 1 -1">
      <Dimension valueReference="1"/><Dimension valueReference="2"/>
    </Float64>
    <Float64 name="C" valueReference="6" causality="parameter" variability="fixed" start="1 0 0 1 1 -1">
      <Dimension valueReference="3"/><Dimension valueReference="1"/>
    </Float64>
    <Float64 name="D" valueReference="7" causality="parameter" variability="fixed" start="0 0 0 0 0 0 0 0 1">
      <Dimension valueReference="3"/><Dimension valueReference="2"/>
    </Float64>
    <Float64 name="u" valueReference="8" causality="input" variability="continuous" start="0 0 0">
      <Dimension valueReference="2"/>
    </Float64>
    <Float64 name="y" valueReference="9" causality="output" variability="continuous" initial="calculated">
      <Dimension valueReference="3"/>
    </Float64>
    <Float64 name="x" valueReference="10" causality="local" variability="continuous" initial="exact" start="1 0">
      <Dimension valueReference="1"/>
    </Float64>
    <Float64 name="der(x)" valueReference="11" causality="local" variability="continuous" initial="calculated" derivative="10">
      <Dimension valueReference="1"/>
    </Float64>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="9" dependencies="8 10"/>
    <ContinuousStateDerivative valueReference="11" dependencies="8 10"/>
    <InitialUnknown valueReference="9"/>
    <InitialUnknown valueReference="11"/>
  </ModelStructure>
</fmiModelDescription>
