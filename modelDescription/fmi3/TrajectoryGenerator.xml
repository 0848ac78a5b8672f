<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="TrajectoryGenerator" instantiationToken="{b7e4a912-2c6d-4f3e-8a1b-5d9c0e7f2a64}" description="Reference trajectories for the piezo stage experiments (sine, complex triangle, steps, table)" version="0.1.0" generationTool="fmi-export (piezo-nanopositioning) 0.1.0" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="TrajectoryGenerator" needsExecutionTool="false" canBeInstantiatedOnlyOncePerProcess="false" canGetAndSetFMUState="true" canSerializeFMUState="true" providesDirectionalDerivatives="false" providesAdjointDerivatives="false" canHandleVariableCommunicationStepSize="true" maxOutputDerivativeOrder="0" providesIntermediateUpdate="false" mightReturnEarlyFromDoStep="false" canReturnEarlyAfterIntermediateUpdate="false" hasEventMode="false"/>
  <UnitDefinitions>
    <Unit name="um"><BaseUnit m="1" factor="1e-6"/></Unit>
    <Unit name="um/s"><BaseUnit m="1" s="-1" factor="1e-6"/></Unit>
    <Unit name="Hz"><BaseUnit s="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="rad"><BaseUnit/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <EnumerationType name="TrajectoryKind">
      <Item name="Sine" value="1" description="amplitude sin(2 pi frequency t + phase) + offset"/>
      <Item name="Triangle" value="2" description="the complex triangular wave (README)"/>
      <Item name="Steps" value="3" description="square wave between step_low and step_high"/>
      <Item name="Table" value="4" description="linear interpolation of resources/table.csv (columns time,x_ref)"/>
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
    <Float64 name="x_ref" valueReference="1" description="Reference position" causality="output" variability="continuous" initial="calculated" unit="um"/>
    <Float64 name="dx_ref" valueReference="2" description="Reference velocity" causality="output" variability="continuous" initial="calculated" unit="um/s"/>
    <Enumeration name="kind" valueReference="10" description="Which signal" causality="parameter" variability="fixed" declaredType="TrajectoryKind" start="1"/>
    <Float64 name="amplitude" valueReference="11" description="Sine amplitude (paper: 18)" causality="parameter" variability="fixed" unit="um" start="18.0"/>
    <Float64 name="frequency" valueReference="12" description="Sine frequency (paper: 1, 50, 100)" causality="parameter" variability="fixed" unit="Hz" start="1.0"/>
    <Float64 name="phase" valueReference="13" description="Sine phase (paper: -pi/2)" causality="parameter" variability="fixed" unit="rad" start="-1.5707963267948966"/>
    <Float64 name="offset" valueReference="14" description="Sine offset (paper: 18)" causality="parameter" variability="fixed" unit="um" start="18.0"/>
    <Float64 name="segment" valueReference="20" description="Complex triangle: time between vertices 0, 20, 8, 36, 14, 28, 4, 16 um" causality="parameter" variability="fixed" unit="s" min="1e-9" start="0.2"/>
    <Float64 name="step_low" valueReference="30" description="Steps: low level" causality="parameter" variability="fixed" unit="um" start="0.0"/>
    <Float64 name="step_high" valueReference="31" description="Steps: high level" causality="parameter" variability="fixed" unit="um" start="18.0"/>
    <Float64 name="step_period" valueReference="32" description="Steps: period of the low/high square wave" causality="parameter" variability="fixed" unit="s" min="1e-9" start="0.5"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1" dependencies=""/>
    <Output valueReference="2" dependencies=""/>
    <InitialUnknown valueReference="1" dependencies=""/>
    <InitialUnknown valueReference="2" dependencies=""/>
  </ModelStructure>
</fmiModelDescription>
