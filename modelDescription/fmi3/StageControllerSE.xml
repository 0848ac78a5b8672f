<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="StageController" instantiationToken="{3f9d1c27-8a4e-4b6f-a2d5-7e0c9b1f6a38}" description="Tracking controller for a piezo nanopositioning stage: PID, SMC, fractional-order SMC (Xu et al.) or adaptive FOSMC" version="0.1.0" generationTool="fmi-export (piezo-nanopositioning) 0.1.0" variableNamingConvention="flat">
  <ScheduledExecution modelIdentifier="StageController" needsExecutionTool="false" canBeInstantiatedOnlyOncePerProcess="false" canGetAndSetFMUState="true" canSerializeFMUState="true" providesDirectionalDerivatives="false" providesAdjointDerivatives="false"/>
  <UnitDefinitions>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="um"><BaseUnit m="1" factor="1e-6"/></Unit>
    <Unit name="um/s"><BaseUnit m="1" s="-1" factor="1e-6"/></Unit>
    <Unit name="1/s"><BaseUnit s="-1"/></Unit>
    <Unit name="um/(V.s)"><BaseUnit kg="-1" m="-1" s="2" A="1" factor="1e-6"/></Unit>
    <Unit name="1/V"><BaseUnit kg="-1" m="-2" s="3" A="1"/></Unit>
    <Unit name="rad/s"><BaseUnit s="-1"/></Unit>
    <Unit name="V/um"><BaseUnit kg="1" m="1" s="-3" A="-1" factor="1000000.0"/></Unit>
    <Unit name="1/V2"><BaseUnit kg="-2" m="-4" s="6" A="2"/></Unit>
    <Unit name="1/V3"><BaseUnit kg="-3" m="-6" s="9" A="3"/></Unit>
    <Unit name="1/V4"><BaseUnit kg="-4" m="-8" s="12" A="4"/></Unit>
    <Unit name="1/V5"><BaseUnit kg="-5" m="-10" s="15" A="5"/></Unit>
    <Unit name="1/V6"><BaseUnit kg="-6" m="-12" s="18" A="6"/></Unit>
    <Unit name="1/V7"><BaseUnit kg="-7" m="-14" s="21" A="7"/></Unit>
    <Unit name="1"><BaseUnit/></Unit>
    <Unit name="1/s2"><BaseUnit s="-2"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <EnumerationType name="Algorithm">
      <Item name="PID" value="1" description="eq. 44"/>
      <Item name="SMC" value="2" description="eq. 45"/>
      <Item name="FOSMC" value="3" description="eqs. 19-22"/>
      <Item name="AFOSMC" value="4" description="eqs. 19-22 + adaptive disturbance bound"/>
    </EnumerationType>
    <EnumerationType name="PidForm">
      <Item name="PerSample" value="1" description="u = kp e + ki sum e + kd (e - e_prev): Table 1 gains per sample"/>
      <Item name="Continuous" value="2" description="u = kp e + ki Ts sum e + kd (e - e_prev)/Ts"/>
    </EnumerationType>
    <EnumerationType name="OustaloupGain">
      <Item name="Paper" value="1" description="eq. 13 literally: (sqrt(wL wH)/wH)^r"/>
      <Item name="Standard" value="2" description="matches |jw|^r at the band centre (FOMCON)"/>
    </EnumerationType>
    <EnumerationType name="ReachingLaw">
      <Item name="TwoPower" value="1" description="u2 = k1 Fal(sigma, eps1, delta1) + k2 Fal(sigma, eps2, delta2) (eq. 21)"/>
      <Item name="Linear" value="2" description="u2 = k_lin sigma"/>
    </EnumerationType>
    <EnumerationType name="Surface">
      <Item name="Literal" value="1" description="sigma = e + lambda D^r e, term lambda D^(r+1) e (eq. 8, 20)"/>
      <Item name="FractionalPi" value="2" description="sigma = e + lambda D^(r-1) e, term lambda D^r e"/>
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
    <Clock name="sample_clock" valueReference="200" description="Sample clock: each tick computes one control update from the inputs at the tick" causality="input" variability="discrete" intervalVariability="constant" intervalDecimal="0.0001" priority="0"/>
    <Float64 name="x_ref" valueReference="1" description="Reference position x_d" causality="input" variability="discrete" clocks="200" unit="um" start="0.0"/>
    <Float64 name="dx_ref" valueReference="2" description="Reference velocity dx_d/dt" causality="input" variability="discrete" clocks="200" unit="um/s" start="0.0"/>
    <Float64 name="x_meas" valueReference="3" description="Measured position x" causality="input" variability="discrete" clocks="200" unit="um" start="0.0"/>
    <Float64 name="u" valueReference="10" description="Control voltage at the DAC, clamped to [u_min, u_max], held over the step" causality="output" variability="discrete" initial="calculated" clocks="200" unit="V"/>
    <Float64 name="e" valueReference="11" description="Tracking error e = x_d - x at the step's start" causality="output" variability="discrete" initial="calculated" clocks="200" unit="um"/>
    <Float64 name="sigma" valueReference="12" description="Sliding surface (SMC: e + lambda int e; FOSMC: eq. 8 or its fractional-PI form); 0 for PID" causality="output" variability="discrete" initial="calculated" clocks="200" unit="um"/>
    <Float64 name="h_hat" valueReference="13" description="Internal Duhem observer state at the applied u" causality="output" variability="discrete" initial="calculated" clocks="200" unit="V"/>
    <Float64 name="u1" valueReference="14" description="FOSMC: u1 of eq. 20; SMC: the bracket of eq. 45; PID: P+I part (V)" causality="output" variability="discrete" initial="calculated" clocks="200" unit="um/s"/>
    <Float64 name="u2" valueReference="15" description="FOSMC: reaching law u2 of eq. 21; AFOSMC: u2 + phi_hat sat(sigma/delta); SMC: a1 eta sgn(sigma); PID: D part (V)" causality="output" variability="discrete" initial="calculated" clocks="200" unit="um/s"/>
    <Enumeration name="algorithm" valueReference="20" description="Control law: PID (eq. 44), SMC (eq. 45), FOSMC (eqs. 19-22), AFOSMC (FOSMC + adaptive disturbance bound)" causality="parameter" variability="fixed" declaredType="Algorithm" start="3"/>
    <Float64 name="u_min" valueReference="21" description="Lower output limit" causality="parameter" variability="fixed" unit="V" start="0.0"/>
    <Float64 name="u_max" valueReference="22" description="Upper output limit" causality="parameter" variability="fixed" unit="V" start="10.0"/>
    <Float64 name="kp" valueReference="30" description="PID proportional gain (Table 1)" causality="parameter" variability="fixed" unit="V/um" start="0.503"/>
    <Float64 name="ki" valueReference="31" description="PID integral gain (Table 1; per sample in the PerSample form, 1/s x V/um in Continuous)" causality="parameter" variability="fixed" unit="V/um" start="1.1358"/>
    <Float64 name="kd" valueReference="32" description="PID derivative gain (Table 1; per sample in the PerSample form, s x V/um in Continuous)" causality="parameter" variability="fixed" unit="V/um" start="0.0015"/>
    <Enumeration name="pid_form" valueReference="33" description="Discretisation of eq. 44, which the paper does not state" causality="parameter" variability="fixed" declaredType="PidForm" start="1"/>
    <Float64 name="smc_lambda" valueReference="40" description="SMC lambda, sigma = e + lambda int e (Table 1)" causality="parameter" variability="fixed" unit="1/s" start="2500.0"/>
    <Float64 name="smc_eta" valueReference="41" description="SMC switching gain eta (Table 1): enters as a1 eta inside a1 u + a2 h_hat(u), so it moves u by a1 eta/(a1 + a2 dh/du), about 0.66 eta on the nominal loop's branches (a1 + a2 f1 = 9250, not a1 = 6140)" causality="parameter" variability="fixed" unit="V" start="0.225"/>
    <Float64 name="lambda" valueReference="50" description="FOSMC lambda. Default 10 with the fractional-PI surface; Table 1's 2000 diverges with the literal surface" causality="parameter" variability="fixed" unit="1" start="10.0"/>
    <Float64 name="r" valueReference="51" description="Fractional order r, 0 &lt;= r &lt; 1 (Table 1: 0.6). r = 0: the integer-order surface sigma = e + lambda int e, term lambda e, no Oustaloup filter (surface = FractionalPi)" causality="parameter" variability="fixed" unit="1" start="0.6"/>
    <Float64 name="eps1" valueReference="52" description="Two-power reaching law exponent eps1 &gt; 1 (Table 1)" causality="parameter" variability="fixed" unit="1" start="2.1"/>
    <Float64 name="eps2" valueReference="53" description="Two-power reaching law exponent 0 &lt; eps2 &lt; 1 (Table 1)" causality="parameter" variability="fixed" unit="1" start="0.9"/>
    <Float64 name="delta1" valueReference="54" description="Fal boundary layer of the eps1 term (Table 1)" causality="parameter" variability="fixed" unit="um" start="0.1"/>
    <Float64 name="delta2" valueReference="55" description="Fal boundary layer of the eps2 term (Table 1)" causality="parameter" variability="fixed" unit="um" start="0.01"/>
    <Float64 name="k1" valueReference="56" description="Reaching law gain k1 (Table 1)" causality="parameter" variability="fixed" unit="um/s" start="400.0"/>
    <Float64 name="k2" valueReference="57" description="Reaching law gain k2 (Table 1)" causality="parameter" variability="fixed" unit="um/s" start="300.0"/>
    <Float64 name="wL" valueReference="58" description="Oustaloup lower band edge (eq. 14)" causality="parameter" variability="fixed" unit="rad/s" start="1.0"/>
    <Float64 name="wH" valueReference="59" description="Oustaloup upper band edge (eq. 14)" causality="parameter" variability="fixed" unit="rad/s" start="1000.0"/>
    <Int32 name="N" valueReference="60" description="Oustaloup order: 2N+1 pole-zero pairs (eq. 13)" causality="parameter" variability="fixed" min="1" max="20" start="1"/>
    <Enumeration name="gain_convention" valueReference="61" description="Constant of eq. 13 (as printed it is right only when wL wH = 1)" causality="parameter" variability="fixed" declaredType="OustaloupGain" start="2"/>
    <Enumeration name="surface" valueReference="62" description="FOSMC sliding surface (the literal eq. 8 diverges at Table 1's lambda = 2000)" causality="parameter" variability="fixed" declaredType="Surface" start="2"/>
    <Float64 name="a0" valueReference="70" description="Internal model a0 (eq. 7)" causality="parameter" variability="fixed" unit="1/s" start="-2000.0"/>
    <Float64 name="a1" valueReference="71" description="Internal model a1 (eq. 7; non-zero)" causality="parameter" variability="fixed" unit="um/(V.s)" start="6140.0"/>
    <Float64 name="a2" valueReference="72" description="Internal model a2 (eq. 7)" causality="parameter" variability="fixed" unit="um/(V.s)" start="3380.0"/>
    <Float64 name="alpha" valueReference="73" description="Internal model alpha (eq. 7)" causality="parameter" variability="fixed" unit="1/V" start="0.3"/>
    <Float64 name="f0" valueReference="80" description="Internal model f0 (eq. 6)" causality="parameter" variability="fixed" unit="V" start="-1.975"/>
    <Float64 name="f1" valueReference="81" description="f1" causality="parameter" variability="fixed" unit="1" start="0.92"/>
    <Float64 name="f2" valueReference="82" description="f2" causality="parameter" variability="fixed" unit="1/V" start="0.012"/>
    <Float64 name="f3" valueReference="83" description="f3" causality="parameter" variability="fixed" unit="1/V2" start="-0.0002"/>
    <Float64 name="f4" valueReference="84" description="f4" causality="parameter" variability="fixed" unit="1/V3" start="0.0"/>
    <Float64 name="f5" valueReference="85" description="f5" causality="parameter" variability="fixed" unit="1/V4" start="0.0"/>
    <Float64 name="f6" valueReference="86" description="f6" causality="parameter" variability="fixed" unit="1/V5" start="0.0"/>
    <Float64 name="f7" valueReference="87" description="f7" causality="parameter" variability="fixed" unit="1/V6" start="0.0"/>
    <Float64 name="g0" valueReference="90" description="Internal model g0 (eq. 6)" causality="parameter" variability="fixed" unit="1" start="0.28"/>
    <Float64 name="g1" valueReference="91" description="g1" causality="parameter" variability="fixed" unit="1/V" start="0.01"/>
    <Float64 name="g2" valueReference="92" description="g2" causality="parameter" variability="fixed" unit="1/V2" start="-0.001"/>
    <Float64 name="g3" valueReference="93" description="g3" causality="parameter" variability="fixed" unit="1/V3" start="0.0"/>
    <Float64 name="g4" valueReference="94" description="g4" causality="parameter" variability="fixed" unit="1/V4" start="0.0"/>
    <Float64 name="g5" valueReference="95" description="g5" causality="parameter" variability="fixed" unit="1/V5" start="0.0"/>
    <Float64 name="g6" valueReference="96" description="g6" causality="parameter" variability="fixed" unit="1/V6" start="0.0"/>
    <Float64 name="g7" valueReference="97" description="g7" causality="parameter" variability="fixed" unit="1/V7" start="0.0"/>
    <Float64 name="u_init" valueReference="100" description="Observer: input held before the start" causality="parameter" variability="fixed" unit="V" start="0.0"/>
    <Float64 name="h_init" valueReference="101" description="Observer: initial hysteresis state" causality="parameter" variability="fixed" unit="V" start="0.0"/>
    <Float64 name="phi_hat" valueReference="16" description="AFOSMC: estimate of the lumped-disturbance bound after the step (the value the next step uses); 0 for the other algorithms" causality="output" variability="discrete" initial="calculated" clocks="200" unit="um/s"/>
    <Float64 name="gamma" valueReference="110" description="AFOSMC adaptation gain: d phi_hat/dt = gamma (|sigma| - delta). Default K^2/4, K = k1 delta1^(eps1-1) + k2 delta2^(eps2-1) = 507 1/s: critically damped adaptation" causality="parameter" variability="fixed" unit="1/s2" start="64000.0"/>
    <Float64 name="delta_a" valueReference="111" description="AFOSMC dead zone (floor of the layer delta = max(delta_a, phi_hat Ts/kappa)) against noise. Default 3 x 6.6 nm, the 4 nm sensor noise on sigma" causality="parameter" variability="fixed" unit="um" start="0.02"/>
    <Float64 name="leak" valueReference="112" description="AFOSMC leakage towards phi_min (sigma-modification). Default 0: projection and layer already bound and forget" causality="parameter" variability="fixed" unit="1/s" start="0.0"/>
    <Float64 name="phi_min" valueReference="113" description="AFOSMC lower projection bound of phi_hat (&gt;= 0). Default 0: no adaptive term without evidence" causality="parameter" variability="fixed" unit="um/s" start="0.0"/>
    <Float64 name="phi_max" valueReference="114" description="AFOSMC upper projection bound of phi_hat. Default 0.1 a1 u_max rounded: a 10 % error of a1 at full output" causality="parameter" variability="fixed" unit="um/s" start="6000.0"/>
    <Float64 name="phi_hat0" valueReference="115" description="AFOSMC initial phi_hat, in [phi_min, phi_max] (default phi_min)" causality="parameter" variability="fixed" unit="um/s" start="0.0"/>
    <Float64 name="kappa" valueReference="116" description="AFOSMC largest per-sample gain of the adaptive term inside its layer, 0 &lt; kappa &lt;= 1. Default: half the largest value that adds no ringing on the paper suite's stage with 500 g" causality="parameter" variability="fixed" unit="1" start="0.1"/>
    <Enumeration name="reaching_law" valueReference="63" description="FOSMC/AFOSMC reaching law u2: TwoPower (eq. 21) or Linear (u2 = k_lin sigma)" causality="parameter" variability="fixed" declaredType="ReachingLaw" start="1"/>
    <Float64 name="k_lin" valueReference="64" description="Gain of the linear reaching law (reaching_law = Linear)" causality="parameter" variability="fixed" unit="1/s" start="1000.0"/>
    <Float64 name="smc_boundary" valueReference="42" description="SMC boundary layer: sgn(sigma) becomes sat(sigma/smc_boundary); 0 is the paper's sgn" causality="parameter" variability="fixed" unit="um" start="0.0"/>
    <Boolean name="pid_feedforward" valueReference="34" description="PID plus the inverse-model feedforward: u = u_ff + PID(e), u_ff solving a1 u + a2 h(u) = dx_ref - a0 x_ref along the reference (u1 then carries u_ff + P + I)" causality="parameter" variability="fixed" start="false"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="10" dependencies="1 2 3" dependenciesKind="dependent dependent dependent"/>
    <Output valueReference="11" dependencies="1 2 3" dependenciesKind="dependent dependent dependent"/>
    <Output valueReference="12" dependencies="1 2 3" dependenciesKind="dependent dependent dependent"/>
    <Output valueReference="13" dependencies="1 2 3" dependenciesKind="dependent dependent dependent"/>
    <Output valueReference="14" dependencies="1 2 3" dependenciesKind="dependent dependent dependent"/>
    <Output valueReference="15" dependencies="1 2 3" dependenciesKind="dependent dependent dependent"/>
    <Output valueReference="16" dependencies="1 2 3" dependenciesKind="dependent dependent dependent"/>
  </ModelStructure>
</fmiModelDescription>
