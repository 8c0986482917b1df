<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Feedthrough" guid="{54280f43-a149-4a79-bc61-790b76171153}"
  description="Every output equals its input, for every FMI 2 variable type"
  generationTool="battery-cosim test FMUs" variableNamingConvention="structured" numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="Feedthrough" canNotUseMemoryManagementFunctions="true"/>
  <CoSimulation modelIdentifier="Feedthrough" canHandleVariableCommunicationStepSize="true"
    canNotUseMemoryManagementFunctions="true"/>
  <TypeDefinitions>
    <SimpleType name="Choice">
      <Enumeration>
        <Item name="first" value="1"/>
        <Item name="second" value="2"/>
        <Item name="third" value="3"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="2" stepSize="0.1"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="Float64_continuous_input" valueReference="1" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="Float64_continuous_output" valueReference="2" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="Float64_discrete_input" valueReference="3" causality="input" variability="discrete"><Real start="0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="Float64_discrete_output" valueReference="4" causality="output" variability="discrete" initial="calculated"><Real/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="Int32_input" valueReference="5" causality="input" variability="discrete"><Integer start="0"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="Int32_output" valueReference="6" causality="output" variability="discrete" initial="calculated"><Integer/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="Boolean_input" valueReference="7" causality="input" variability="discrete"><Boolean start="false"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="Boolean_output" valueReference="8" causality="output" variability="discrete" initial="calculated"><Boolean/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="String_input" valueReference="9" causality="input" variability="discrete"><String start="text"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="String_output" valueReference="10" causality="output" variability="discrete" initial="calculated"><String/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="Enumeration_input" valueReference="11" causality="input" variability="discrete"><Enumeration declaredType="Choice" start="1"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="Enumeration_output" valueReference="12" causality="output" variability="discrete" initial="calculated"><Enumeration declaredType="Choice"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies="1"/>
      <Unknown index="4" dependencies="3"/>
      <Unknown index="6" dependencies="5"/>
      <Unknown index="8" dependencies="7"/>
      <Unknown index="10" dependencies="9"/>
      <Unknown index="12" dependencies="11"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies="1"/>
      <Unknown index="4" dependencies="3"/>
      <Unknown index="6" dependencies="5"/>
      <Unknown index="8" dependencies="7"/>
      <Unknown index="10" dependencies="9"/>
      <Unknown index="12" dependencies="11"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
