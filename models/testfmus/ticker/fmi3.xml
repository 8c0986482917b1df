<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Ticker" instantiationToken="{e2d8fd48-51ef-441d-a9ed-96a230b75dd7}"
  description="Counts the activations of a periodic input clock: Scheduled Execution only"
  generationTool="battery-cosim test FMUs" variableNamingConvention="structured">
  <ScheduledExecution modelIdentifier="Ticker"/>
  <DefaultExperiment startTime="0" stopTime="5"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Clock name="tick" valueReference="1" causality="input" intervalVariability="constant" intervalDecimal="0.5"/>
    <Int32 name="count" valueReference="2" causality="output" variability="discrete" clocks="1" initial="calculated" description="activations of tick"/>
    <Float64 name="last_tick" valueReference="3" causality="output" variability="discrete" clocks="1" initial="calculated" description="time of the last activation"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2" dependencies=""/>
    <Output valueReference="3" dependencies=""/>
  </ModelStructure>
</fmiModelDescription>
