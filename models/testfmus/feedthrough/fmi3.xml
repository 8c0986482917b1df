<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Feedthrough" instantiationToken="{9f54f95e-2159-44b2-ae9b-b7a2d20b6763}"
  description="Every output equals its input, for every FMI 3 variable type"
  generationTool="battery-cosim test FMUs" variableNamingConvention="structured">
  <ModelExchange modelIdentifier="Feedthrough"/>
  <CoSimulation modelIdentifier="Feedthrough" canHandleVariableCommunicationStepSize="true"/>
  <TypeDefinitions>
    <EnumerationType name="Choice">
      <Item name="first" value="1"/>
      <Item name="second" value="2"/>
      <Item name="third" value="3"/>
    </EnumerationType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="2" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float32 name="Float32_continuous_input" valueReference="1" causality="input" variability="continuous" start="0"/>
    <Float32 name="Float32_continuous_output" valueReference="2" causality="output" variability="continuous" initial="calculated"/>
    <Float32 name="Float32_discrete_input" valueReference="3" causality="input" variability="discrete" start="0"/>
    <Float32 name="Float32_discrete_output" valueReference="4" causality="output" variability="discrete" initial="calculated"/>
    <Float64 name="Float64_continuous_input" valueReference="5" causality="input" variability="continuous" start="0"/>
    <Float64 name="Float64_continuous_output" valueReference="6" causality="output" variability="continuous" initial="calculated"/>
    <Float64 name="Float64_discrete_input" valueReference="7" causality="input" variability="discrete" start="0"/>
    <Float64 name="Float64_discrete_output" valueReference="8" causality="output" variability="discrete" initial="calculated"/>
    <Int8 name="Int8_input" valueReference="9" causality="input" variability="discrete" start="0"/>
    <Int8 name="Int8_output" valueReference="10" causality="output" variability="discrete" initial="calculated"/>
    <UInt8 name="UInt8_input" valueReference="11" causality="input" variability="discrete" start="0"/>
    <UInt8 name="UInt8_output" valueReference="12" causality="output" variability="discrete" initial="calculated"/>
    <Int16 name="Int16_input" valueReference="13" causality="input" variability="discrete" start="0"/>
    <Int16 name="Int16_output" valueReference="14" causality="output" variability="discrete" initial="calculated"/>
    <UInt16 name="UInt16_input" valueReference="15" causality="input" variability="discrete" start="0"/>
    <UInt16 name="UInt16_output" valueReference="16" causality="output" variability="discrete" initial="calculated"/>
    <Int32 name="Int32_input" valueReference="17" causality="input" variability="discrete" start="0"/>
    <Int32 name="Int32_output" valueReference="18" causality="output" variability="discrete" initial="calculated"/>
    <UInt32 name="UInt32_input" valueReference="19" causality="input" variability="discrete" start="0"/>
    <UInt32 name="UInt32_output" valueReference="20" causality="output" variability="discrete" initial="calculated"/>
    <Int64 name="Int64_input" valueReference="21" causality="input" variability="discrete" start="0"/>
    <Int64 name="Int64_output" valueReference="22" causality="output" variability="discrete" initial="calculated"/>
    <UInt64 name="UInt64_input" valueReference="23" causality="input" variability="discrete" start="0"/>
    <UInt64 name="UInt64_output" valueReference="24" causality="output" variability="discrete" initial="calculated"/>
    <Boolean name="Boolean_input" valueReference="25" causality="input" variability="discrete" start="false"/>
    <Boolean name="Boolean_output" valueReference="26" causality="output" variability="discrete" initial="calculated"/>
    <String name="String_input" valueReference="27" causality="input" variability="discrete"><Start value="text"/></String>
    <String name="String_output" valueReference="28" causality="output" variability="discrete" initial="calculated"/>
    <Binary name="Binary_input" valueReference="29" causality="input" variability="discrete"><Start value="0ff0"/></Binary>
    <Binary name="Binary_output" valueReference="30" causality="output" variability="discrete" initial="calculated"/>
    <Enumeration name="Enumeration_input" valueReference="31" causality="input" variability="discrete" declaredType="Choice" start="1"/>
    <Enumeration name="Enumeration_output" valueReference="32" causality="output" variability="discrete" declaredType="Choice" initial="calculated"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2" dependencies="1"/>
    <Output valueReference="4" dependencies="3"/>
    <Output valueReference="6" dependencies="5"/>
    <Output valueReference="8" dependencies="7"/>
    <Output valueReference="10" dependencies="9"/>
    <Output valueReference="12" dependencies="11"/>
    <Output valueReference="14" dependencies="13"/>
    <Output valueReference="16" dependencies="15"/>
    <Output valueReference="18" dependencies="17"/>
    <Output valueReference="20" dependencies="19"/>
    <Output valueReference="22" dependencies="21"/>
    <Output valueReference="24" dependencies="23"/>
    <Output valueReference="26" dependencies="25"/>
    <Output valueReference="28" dependencies="27"/>
    <Output valueReference="30" dependencies="29"/>
    <Output valueReference="32" dependencies="31"/>
    <InitialUnknown valueReference="2" dependencies="1"/>
    <InitialUnknown valueReference="4" dependencies="3"/>
    <InitialUnknown valueReference="6" dependencies="5"/>
    <InitialUnknown valueReference="8" dependencies="7"/>
    <InitialUnknown valueReference="10" dependencies="9"/>
    <InitialUnknown valueReference="12" dependencies="11"/>
    <InitialUnknown valueReference="14" dependencies="13"/>
    <InitialUnknown valueReference="16" dependencies="15"/>
    <InitialUnknown valueReference="18" dependencies="17"/>
    <InitialUnknown valueReference="20" dependencies="19"/>
    <InitialUnknown valueReference="22" dependencies="21"/>
    <InitialUnknown valueReference="24" dependencies="23"/>
    <InitialUnknown valueReference="26" dependencies="25"/>
    <InitialUnknown valueReference="28" dependencies="27"/>
    <InitialUnknown valueReference="30" dependencies="29"/>
    <InitialUnknown valueReference="32" dependencies="31"/>
  </ModelStructure>
</fmiModelDescription>
