<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="VanDerPol" guid="{74769cb6-0b2a-4375-9623-96546f37103b}"
  description="The Van der Pol oscillator, with directional derivatives"
  generationTool="battery-cosim test FMUs" variableNamingConvention="structured" numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="VanDerPol" providesDirectionalDerivative="true"
    canNotUseMemoryManagementFunctions="true"/>
  <CoSimulation modelIdentifier="VanDerPol" canHandleVariableCommunicationStepSize="true"
    providesDirectionalDerivative="true" canNotUseMemoryManagementFunctions="true"/>
  <DefaultExperiment startTime="0" stopTime="20" stepSize="0.1"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="x0" valueReference="1" causality="output" variability="continuous" initial="exact"><Real start="2"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="der(x0)" valueReference="2" causality="local" variability="continuous" initial="calculated"><Real derivative="1"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="x1" valueReference="3" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="der(x1)" valueReference="4" causality="local" variability="continuous" initial="calculated"><Real derivative="3"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="mu" valueReference="5" causality="parameter" variability="fixed" description="damping"><Real start="1"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies="1"/>
      <Unknown index="3" dependencies="3"/>
    </Outputs>
    <Derivatives>
      <Unknown index="2" dependencies="3"/>
      <Unknown index="4" dependencies="1 3"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="2"/>
      <Unknown index="4"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
