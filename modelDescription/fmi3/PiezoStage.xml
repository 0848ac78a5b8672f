<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="PiezoStage" instantiationToken="{8c2f6a3e-5d1b-4e7a-9f0c-3b6d2e1a7c45}" description="Piezoelectric nanopositioning stage: Duhem hysteresis model (Xu et al., eq. 7) with optional flexure, amplifier, converters and sensor noise" version="0.1.0" generationTool="fmi-export (piezo-nanopositioning) 0.1.0" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="PiezoStage" needsExecutionTool="false" canBeInstantiatedOnlyOncePerProcess="false" canGetAndSetFMUState="true" canSerializeFMUState="true" providesDirectionalDerivatives="false" providesAdjointDerivatives="false" canHandleVariableCommunicationStepSize="true" maxOutputDerivativeOrder="0" providesIntermediateUpdate="false" mightReturnEarlyFromDoStep="false" canReturnEarlyAfterIntermediateUpdate="false" hasEventMode="false"/>
  <UnitDefinitions>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="um"><BaseUnit m="1" factor="1e-6"/></Unit>
    <Unit name="um/s"><BaseUnit m="1" s="-1" factor="1e-6"/></Unit>
    <Unit name="1/s"><BaseUnit s="-1"/></Unit>
    <Unit name="um/(V.s)"><BaseUnit kg="-1" m="-1" s="2" A="1" factor="1e-6"/></Unit>
    <Unit name="1/V"><BaseUnit kg="-1" m="-2" s="3" A="1"/></Unit>
    <Unit name="1/V2"><BaseUnit kg="-2" m="-4" s="6" A="2"/></Unit>
    <Unit name="1/V3"><BaseUnit kg="-3" m="-6" s="9" A="3"/></Unit>
    <Unit name="1/V4"><BaseUnit kg="-4" m="-8" s="12" A="4"/></Unit>
    <Unit name="1/V5"><BaseUnit kg="-5" m="-10" s="15" A="5"/></Unit>
    <Unit name="1/V6"><BaseUnit kg="-6" m="-12" s="18" A="6"/></Unit>
    <Unit name="1/V7"><BaseUnit kg="-7" m="-14" s="21" A="7"/></Unit>
    <Unit name="1"><BaseUnit/></Unit>
    <Unit name="Hz"><BaseUnit s="-1"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="V/s"><BaseUnit kg="1" m="2" s="-4" A="-1"/></Unit>
    <Unit name="nm"><BaseUnit m="1" factor="1e-9"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <EnumerationType name="PlantModel">
      <Item name="Duhem" value="1" description="eq. 7: first-order linear part driven by the Duhem hysteresis"/>
      <Item name="ThirdOrder" value="2" description="corrected eq. 4: third-order electromechanical model (the printed eq. 4 lacks one derivative order in each of its first three terms)"/>
    </EnumerationType>
  </TypeDefinitions>
  <LogCategories>
    <Category name="logStatusWarning" description="Log messages with status fmi3Warning"/>
    <Category name="logStatusError" description="Log messages with status fmi3Error (and fmi3Discard)"/>
    <Category name="logStatusFatal" description="Log messages with status fmi3Fatal"/>
    <Category name="logCalls" description="Log every FMI function call"/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.0001"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" description="Simulation time" causality="independent" variability="continuous"/>
    <Float64 name="u" valueReference="1" description="Control voltage at the DAC (before the 15x amplifier), held over the step" causality="input" variability="continuous" unit="V" start="0.0"/>
    <Float64 name="phi" valueReference="2" description="Lumped disturbance phi of eq. 7" causality="input" variability="continuous" unit="um/s" start="0.0"/>
    <Float64 name="x" valueReference="10" description="Measured displacement (flexure, ADC and sensor noise applied)" causality="output" variability="continuous" initial="calculated" unit="um"/>
    <Float64 name="h" valueReference="11" description="Duhem hysteresis state h (eq. 7)" causality="output" variability="continuous" initial="calculated" unit="V"/>
    <Float64 name="v_amp" valueReference="12" description="Amplifier output voltage at the stage" causality="output" variability="continuous" initial="calculated" unit="V"/>
    <Float64 name="x_true" valueReference="13" description="True displacement of the platform (before sensor effects)" causality="output" variability="continuous" initial="calculated" unit="um"/>
    <Float64 name="a0" valueReference="20" description="a0 of eq. 7" causality="parameter" variability="fixed" unit="1/s" start="-2000.0"/>
    <Float64 name="a1" valueReference="21" description="a1 of eq. 7 (must be non-zero)" causality="parameter" variability="fixed" unit="um/(V.s)" start="6140.0"/>
    <Float64 name="a2" valueReference="22" description="a2 of eq. 7" causality="parameter" variability="fixed" unit="um/(V.s)" start="3380.0"/>
    <Float64 name="alpha" valueReference="23" description="alpha of eq. 7" causality="parameter" variability="fixed" unit="1/V" start="0.3"/>
    <Float64 name="f0" valueReference="30" description="f(u) = f0 + f1 u + ... + f7 u^7 (eq. 6)" causality="parameter" variability="fixed" unit="V" start="-1.975"/>
    <Float64 name="f1" valueReference="31" description="f1 (eq. 6)" causality="parameter" variability="fixed" unit="1" start="0.92"/>
    <Float64 name="f2" valueReference="32" description="f2 (eq. 6)" causality="parameter" variability="fixed" unit="1/V" start="0.012"/>
    <Float64 name="f3" valueReference="33" description="f3 (eq. 6)" causality="parameter" variability="fixed" unit="1/V2" start="-0.0002"/>
    <Float64 name="f4" valueReference="34" description="f4 (eq. 6; 0 for the paper's p = 3)" causality="parameter" variability="fixed" unit="1/V3" start="0.0"/>
    <Float64 name="f5" valueReference="35" description="f5" causality="parameter" variability="fixed" unit="1/V4" start="0.0"/>
    <Float64 name="f6" valueReference="36" description="f6" causality="parameter" variability="fixed" unit="1/V5" start="0.0"/>
    <Float64 name="f7" valueReference="37" description="f7" causality="parameter" variability="fixed" unit="1/V6" start="0.0"/>
    <Float64 name="g0" valueReference="40" description="g(u) = g0 + g1 u + ... + g7 u^7 (eq. 6)" causality="parameter" variability="fixed" unit="1" start="0.28"/>
    <Float64 name="g1" valueReference="41" description="g1 (eq. 6)" causality="parameter" variability="fixed" unit="1/V" start="0.01"/>
    <Float64 name="g2" valueReference="42" description="g2 (eq. 6)" causality="parameter" variability="fixed" unit="1/V2" start="-0.001"/>
    <Float64 name="g3" valueReference="43" description="g3 (0 for the paper's q = 2)" causality="parameter" variability="fixed" unit="1/V3" start="0.0"/>
    <Float64 name="g4" valueReference="44" description="g4" causality="parameter" variability="fixed" unit="1/V4" start="0.0"/>
    <Float64 name="g5" valueReference="45" description="g5" causality="parameter" variability="fixed" unit="1/V5" start="0.0"/>
    <Float64 name="g6" valueReference="46" description="g6" causality="parameter" variability="fixed" unit="1/V6" start="0.0"/>
    <Float64 name="g7" valueReference="47" description="g7" causality="parameter" variability="fixed" unit="1/V7" start="0.0"/>
    <Boolean name="flexure" valueReference="50" description="Enable the flexure mode (unity DC gain second-order)" causality="parameter" variability="fixed" start="false"/>
    <Float64 name="f_n" valueReference="51" description="Unloaded natural frequency; loaded: f_n / sqrt(1 + m_load/m_eff)" causality="parameter" variability="fixed" unit="Hz" min="0.001" start="1500.0"/>
    <Float64 name="zeta" valueReference="52" description="Damping ratio of the flexure mode" causality="parameter" variability="fixed" unit="1" min="0.0" start="0.3"/>
    <Float64 name="m_load" valueReference="53" description="Payload on the stage (tunable: a change mid-run applies from the next step)" causality="parameter" variability="tunable" unit="kg" min="0.0" start="0.0"/>
    <Float64 name="m_eff" valueReference="54" description="Effective moving mass of the unloaded stage" causality="parameter" variability="fixed" unit="kg" min="1e-9" start="0.5"/>
    <Float64 name="amp_gain" valueReference="60" description="Amplifier gain (stage V per DAC V)" causality="parameter" variability="fixed" unit="1" start="15.0"/>
    <Boolean name="amp_saturation" valueReference="61" description="Clamp the amplifier output to [v_min, v_max]" causality="parameter" variability="fixed" start="false"/>
    <Float64 name="v_min" valueReference="62" description="Amplifier output lower limit" causality="parameter" variability="fixed" unit="V" start="0.0"/>
    <Float64 name="v_max" valueReference="63" description="Amplifier output upper limit" causality="parameter" variability="fixed" unit="V" start="150.0"/>
    <Float64 name="slew_rate" valueReference="64" description="Amplifier slew limit at the stage (0 = off; 100 mA into 3.6 uF is 2.8e4 V/s)" causality="parameter" variability="fixed" unit="V/s" min="0.0" start="0.0"/>
    <Int32 name="dac_bits" valueReference="70" description="DAC resolution in bits applied to u (0 = ideal)" causality="parameter" variability="fixed" min="0" max="32" start="0"/>
    <Float64 name="dac_min" valueReference="71" description="DAC range lower end" causality="parameter" variability="fixed" unit="V" start="0.0"/>
    <Float64 name="dac_max" valueReference="72" description="DAC range upper end" causality="parameter" variability="fixed" unit="V" start="10.0"/>
    <Int32 name="adc_bits" valueReference="73" description="Sensor ADC resolution in bits applied to x (0 = ideal)" causality="parameter" variability="fixed" min="0" max="32" start="0"/>
    <Float64 name="adc_min" valueReference="74" description="ADC range lower end, in um" causality="parameter" variability="fixed" unit="um" start="-40.0"/>
    <Float64 name="adc_max" valueReference="75" description="ADC range upper end, in um" causality="parameter" variability="fixed" unit="um" start="40.0"/>
    <Float64 name="noise_rms" valueReference="80" description="Sensor noise, RMS (white Gaussian, one sample per step)" causality="parameter" variability="fixed" unit="nm" min="0.0" start="0.0"/>
    <Int32 name="seed" valueReference="81" description="Noise seed: same seed, same noise" causality="parameter" variability="fixed" start="1"/>
    <Float64 name="x0" valueReference="90" description="Initial displacement" causality="parameter" variability="fixed" unit="um" start="0.0"/>
    <Float64 name="h0" valueReference="91" description="Initial hysteresis state" causality="parameter" variability="fixed" unit="V" start="0.0"/>
    <Float64 name="u0" valueReference="92" description="Input held before the start time" causality="parameter" variability="fixed" unit="V" start="0.0"/>
    <Enumeration name="model" valueReference="95" description="Linear dynamics: Duhem (eq. 7) or ThirdOrder (eq. 4)" causality="parameter" variability="fixed" declaredType="PlantModel" start="1"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="10" dependencies=""/>
    <Output valueReference="11" dependencies=""/>
    <Output valueReference="12" dependencies=""/>
    <Output valueReference="13" dependencies=""/>
    <InitialUnknown valueReference="10" dependencies=""/>
    <InitialUnknown valueReference="11" dependencies=""/>
    <InitialUnknown valueReference="12" dependencies=""/>
    <InitialUnknown valueReference="13" dependencies=""/>
  </ModelStructure>
</fmiModelDescription>
