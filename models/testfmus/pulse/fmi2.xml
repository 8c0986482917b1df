<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Pulse" guid="{1fd9be5f-bc76-4db8-8513-e76eabf1bad9}"
  description="A pulse train switched by state events, without continuous states"
  generationTool="battery-cosim test FMUs" variableNamingConvention="structured" numberOfEventIndicators="1">
  <ModelExchange modelIdentifier="Pulse" canNotUseMemoryManagementFunctions="true"/>
  <CoSimulation modelIdentifier="Pulse" canHandleVariableCommunicationStepSize="true"
    canNotUseMemoryManagementFunctions="true"/>
  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="2.5" stepSize="0.01"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="period" valueReference="1" causality="parameter" variability="fixed"><Real unit="s" start="1" min="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="duty" valueReference="2" causality="parameter" variability="fixed" description="fraction of the period at amplitude"><Real start="0.5" min="0" max="1"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="amplitude" valueReference="3" causality="parameter" variability="fixed"><Real start="1"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="y" valueReference="4" causality="output" variability="discrete" initial="calculated"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="4" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="4"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
