<?xml version="1.0" encoding="UTF-8"?>
<!-- LcoPouchEcm: hand-written model description of the C plant LcoPouchEcm.c (FMI 2.0,
     Model Exchange only). Value reference = index - 1, as LcoPouchEcm.c numbers them. -->
<fmiModelDescription fmiVersion="2.0" modelName="LcoPouchEcm"
  guid="{5f3e9a47-2c1b-4d8e-9f60-7a1c2b3d4e5f}"
  description="Enertech 2.28 Ah LiCoO2|graphite pouch cell (Ai2020 OCV), two-RC equivalent circuit, Arrhenius series resistance, entropic OCV, lumped thermal model, steep ends beyond 3.0-4.2 V; current in mA positive on charge, degC, coolant in degF, fault heat in mW"
  author="battery-cosim (foreign-plant fixture)" generationTool="hand-written C"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="LcoPouchEcm" canNotUseMemoryManagementFunctions="true">
    <SourceFiles>
      <File name="LcoPouchEcm.c"/>
    </SourceFiles>
  </ModelExchange>
  <UnitDefinitions>
    <Unit name="mAh"><BaseUnit s="1" A="1" factor="3.6"/></Unit>
    <Unit name="%"><BaseUnit factor="0.01"/></Unit>
    <Unit name="degC"><BaseUnit K="1" offset="273.15"/></Unit>
    <Unit name="degF"><BaseUnit K="1" factor="0.5555555555555556" offset="255.37222222222223"/></Unit>
    <Unit name="Ohm"><BaseUnit kg="1" m="2" s="-3" A="-2"/></Unit>
    <Unit name="K"><BaseUnit K="1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="J/K"><BaseUnit kg="1" m="2" s="-2" K="-1"/></Unit>
    <Unit name="W/K"><BaseUnit kg="1" m="2" s="-3" K="-1"/></Unit>
    <Unit name="mA"><BaseUnit A="1" factor="0.001"/></Unit>
    <Unit name="mW"><BaseUnit kg="1" m="2" s="-3" factor="0.001"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="1/s"><BaseUnit s="-1"/></Unit>
    <Unit name="V/s"><BaseUnit kg="1" m="2" s="-4" A="-1"/></Unit>
    <Unit name="K/s"><BaseUnit s="-1" K="1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="errors: bad parameters, non-finite inputs, a state outside the model's range"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="3600" tolerance="1e-06"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="nominalCapacity" valueReference="0" description="Charge between 3.0 V and 4.2 V at rest, 25 degC [mAh]" causality="parameter" variability="fixed" initial="exact"><Real unit="mAh" start="2280" min="1"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="initialStateOfCharge" valueReference="1" description="Initial state of charge [%]" causality="parameter" variability="fixed" initial="exact"><Real unit="%" start="50" min="0" max="100"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="initialTemperature" valueReference="2" description="Initial cell temperature [degC]" causality="parameter" variability="fixed" initial="exact"><Real unit="degC" start="25" min="-70" max="150"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="seriesResistance" valueReference="3" description="Series resistance at 25 degC [Ohm]" causality="parameter" variability="fixed" initial="exact"><Real unit="Ohm" start="0.03" min="0"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="activationTemperature" valueReference="4" description="Arrhenius temperature of the series resistance [K]" causality="parameter" variability="fixed" initial="exact"><Real unit="K" start="2800"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="fastResistance" valueReference="5" description="Resistance of the fast RC pair [Ohm]" causality="parameter" variability="fixed" initial="exact"><Real unit="Ohm" start="0.012" min="0"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="fastTimeConstant" valueReference="6" description="Time constant of the fast RC pair [s]" causality="parameter" variability="fixed" initial="exact"><Real unit="s" start="25" min="0"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="slowResistance" valueReference="7" description="Resistance of the slow RC pair [Ohm]" causality="parameter" variability="fixed" initial="exact"><Real unit="Ohm" start="0.018" min="0"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="slowTimeConstant" valueReference="8" description="Time constant of the slow RC pair [s]" causality="parameter" variability="fixed" initial="exact"><Real unit="s" start="700" min="0"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="heatCapacity" valueReference="9" description="Heat capacity of the cell [J/K]" causality="parameter" variability="fixed" initial="exact"><Real unit="J/K" start="40.9312" min="0"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="coolingConductance" valueReference="10" description="Heat-transfer conductance to the coolant [W/K]" causality="parameter" variability="fixed" initial="exact"><Real unit="W/K" start="0.211694" min="0"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="cellCurrent" valueReference="11" description="Cell current [mA], POSITIVE WHEN CHARGING" causality="input" variability="continuous"><Real unit="mA" start="0"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="coolantTemperature" valueReference="12" description="Coolant temperature [degF]" causality="input" variability="continuous"><Real unit="degF" start="77"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="faultHeat" valueReference="13" description="Abnormal heat of a thermal fault [mW]" causality="input" variability="continuous"><Real unit="mW" start="0" min="0"/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="terminalVoltage" valueReference="14" description="Terminal voltage [V]" causality="output" variability="continuous" initial="calculated"><Real unit="V"/></ScalarVariable>
    <!-- 16 --><ScalarVariable name="cellTemperature" valueReference="15" description="Cell temperature [degC]" causality="output" variability="continuous" initial="calculated"><Real unit="degC"/></ScalarVariable>
    <!-- 17 --><ScalarVariable name="stateOfCharge" valueReference="16" description="State of charge [%]" causality="output" variability="continuous" initial="calculated"><Real unit="%"/></ScalarVariable>
    <!-- 18 --><ScalarVariable name="x_soc" valueReference="17" description="State: state of charge [1]" causality="local" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <!-- 19 --><ScalarVariable name="der(x_soc)" valueReference="18" description="Derivative of x_soc [1/s]" causality="local" variability="continuous" initial="calculated"><Real unit="1/s" derivative="18"/></ScalarVariable>
    <!-- 20 --><ScalarVariable name="x_vFast" valueReference="19" description="State: voltage of the fast RC pair [V]" causality="local" variability="continuous" initial="calculated"><Real unit="V" nominal="0.01"/></ScalarVariable>
    <!-- 21 --><ScalarVariable name="der(x_vFast)" valueReference="20" description="Derivative of x_vFast [V/s]" causality="local" variability="continuous" initial="calculated"><Real unit="V/s" derivative="20"/></ScalarVariable>
    <!-- 22 --><ScalarVariable name="x_vSlow" valueReference="21" description="State: voltage of the slow RC pair [V]" causality="local" variability="continuous" initial="calculated"><Real unit="V" nominal="0.01"/></ScalarVariable>
    <!-- 23 --><ScalarVariable name="der(x_vSlow)" valueReference="22" description="Derivative of x_vSlow [V/s]" causality="local" variability="continuous" initial="calculated"><Real unit="V/s" derivative="22"/></ScalarVariable>
    <!-- 24 --><ScalarVariable name="x_temperature" valueReference="23" description="State: cell temperature [K]" causality="local" variability="continuous" initial="calculated"><Real unit="K" nominal="300"/></ScalarVariable>
    <!-- 25 --><ScalarVariable name="der(x_temperature)" valueReference="24" description="Derivative of x_temperature [K/s]" causality="local" variability="continuous" initial="calculated"><Real unit="K/s" derivative="24"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="15" dependencies="12 18 20 22 24"/>
      <Unknown index="16" dependencies="24"/>
      <Unknown index="17" dependencies="18"/>
    </Outputs>
    <Derivatives>
      <Unknown index="19" dependencies="12"/>
      <Unknown index="21" dependencies="12 20"/>
      <Unknown index="23" dependencies="12 22"/>
      <Unknown index="25" dependencies="12 13 14 18 20 22 24"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="15"/>
      <Unknown index="16"/>
      <Unknown index="17"/>
      <Unknown index="18"/>
      <Unknown index="19"/>
      <Unknown index="20"/>
      <Unknown index="21"/>
      <Unknown index="22"/>
      <Unknown index="23"/>
      <Unknown index="24"/>
      <Unknown index="25"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
