<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Dahlquist" guid="{88fb7450-7863-4c4b-9e53-9afaaad4e948}"
  description="The test equation x' = -k x (Co-Simulation: explicit Euler, fixed step 0.1 s)"
  generationTool="battery-cosim test FMUs" variableNamingConvention="structured" numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="Dahlquist" canNotUseMemoryManagementFunctions="true"/>
  <CoSimulation modelIdentifier="Dahlquist" canHandleVariableCommunicationStepSize="true"
    canNotUseMemoryManagementFunctions="true"/>
  <UnitDefinitions>
    <Unit name="1/s"><BaseUnit s="-1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.1"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="x" valueReference="1" causality="output" variability="continuous" initial="exact"><Real start="1"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="der(x)" valueReference="2" causality="local" variability="continuous" initial="calculated"><Real derivative="1"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="k" valueReference="3" causality="parameter" variability="fixed" description="decay rate"><Real unit="1/s" start="1"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies="1"/>
    </Outputs>
    <Derivatives>
      <Unknown index="2" dependencies="1"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="2"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
