<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Stair" guid="{c56c72be-09e0-4cda-b66b-a161dfd387a4}"
  description="A counter stepping up at every second (time events) that ends the simulation at 9 s"
  generationTool="battery-cosim test FMUs" variableNamingConvention="structured" numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="Stair" canNotUseMemoryManagementFunctions="true"/>
  <CoSimulation modelIdentifier="Stair" canHandleVariableCommunicationStepSize="true"
    canNotUseMemoryManagementFunctions="true"/>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.2"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="counter" valueReference="1" causality="output" variability="discrete" initial="exact" description="1 + whole seconds elapsed"><Integer start="1"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies=""/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
