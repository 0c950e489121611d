<?xml version="1.0" encoding="UTF-8"?>
<!-- Template: plant_fmu/build.py replaces @GUID@ by a GUID derived from the source hash and writes
     the same GUID into sources/guid.h, which fmi2Instantiate compares. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="HairpinBender"
  guid="@GUID@"
  description="Rotary draw bending machine for rectangular hairpin wire: elastic-plastic Swift bending of a rounded-rectangle section, elastic springback, and machine effects (head compliance, die home offset, clamp slip, part scatter)"
  generationTool="hairpin-watch plant_fmu/build.py"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="HairpinBender"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"
    canNotUseMemoryManagementFunctions="false">
    <SourceFiles>
      <File name="model.c"/>
      <File name="fmi2_glue.c"/>
    </SourceFiles>
  </CoSimulation>

  <UnitDefinitions>
    <Unit name="mm"><BaseUnit m="1" factor="0.001"/></Unit>
    <Unit name="deg"><BaseUnit rad="1" factor="0.017453292519943295"/></Unit>
    <Unit name="GPa"><BaseUnit kg="1" m="-1" s="-2" factor="1e9"/></Unit>
    <Unit name="MPa"><BaseUnit kg="1" m="-1" s="-2" factor="1e6"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="mm/s"><BaseUnit m="1" s="-1" factor="0.001"/></Unit>
    <Unit name="deg/s"><BaseUnit rad="1" s="-1" factor="0.017453292519943295"/></Unit>
    <Unit name="deg/(N.m)"><BaseUnit kg="-1" m="-2" s="2" rad="1" factor="0.017453292519943295"/></Unit>
    <Unit name="1"><BaseUnit/></Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0" stopTime="3" stepSize="0.01"/>

  <ModelVariables>
    <!-- 1 --><ScalarVariable name="wire_width_mm" valueReference="1" causality="parameter" variability="fixed" initial="exact" description="conductor width (across the bending plane for bend_axis 0)"><Real unit="mm" start="4.5"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="wire_height_mm" valueReference="2" causality="parameter" variability="fixed" initial="exact" description="conductor height (in the bending plane for bend_axis 0)"><Real unit="mm" start="2.36"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="wire_edge_radius_mm" valueReference="3" causality="parameter" variability="fixed" initial="exact" description="edge radius of the conductor"><Real unit="mm" start="0.7"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="coating_mm" valueReference="4" causality="parameter" variability="fixed" initial="exact" description="enamel thickness (no stiffness; moves the centerline off the die)"><Real unit="mm" start="0.1"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="youngs_modulus_gpa" valueReference="5" causality="parameter" variability="fixed" initial="exact" description="Young's modulus of the batch"><Real unit="GPa" start="88"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="swift_k_mpa" valueReference="6" causality="parameter" variability="fixed" initial="exact" description="Swift flow curve sigma = K (eps0 + eps_p)^n: K"><Real unit="MPa" start="441"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="swift_eps0" valueReference="7" causality="parameter" variability="fixed" initial="exact" description="Swift flow curve: eps0"><Real unit="1" start="0.002"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="swift_n" valueReference="8" causality="parameter" variability="fixed" initial="exact" description="Swift flow curve: n"><Real unit="1" start="0.33"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="head_compliance_deg_per_nm" valueReference="9" causality="parameter" variability="fixed" initial="exact" description="bending head deflection per bending moment (real machine)"><Real unit="deg/(N.m)" start="0.25"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="die_home_offset_deg" valueReference="10" causality="parameter" variability="fixed" initial="exact" description="home position error of the bending die (real machine)"><Real unit="deg" start="0.3"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="clamp_slip_deg_per_nm" valueReference="11" causality="parameter" variability="fixed" initial="exact" description="wire slip in the clamp per bending moment (real machine)"><Real unit="deg/(N.m)" start="0.1"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="part_scatter" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="relative standard deviation of E and K from part to part (real machine)"><Real unit="1" start="0" min="0" max="0.3"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="free_length_mm" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="free wire length beside the bend zone that is bent elastically by the moment and recovers"><Real unit="mm" start="0.5" min="0"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="feed_speed_mm_per_s" valueReference="14" causality="parameter" variability="fixed" initial="exact"><Real unit="mm/s" start="250"/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="rotation_speed_deg_per_s" valueReference="15" causality="parameter" variability="fixed" initial="exact"><Real unit="deg/s" start="360"/></ScalarVariable>
    <!-- 16 --><ScalarVariable name="die_speed_deg_per_s" valueReference="16" causality="parameter" variability="fixed" initial="exact"><Real unit="deg/s" start="90"/></ScalarVariable>
    <!-- 17 --><ScalarVariable name="die_return_speed_deg_per_s" valueReference="17" causality="parameter" variability="fixed" initial="exact"><Real unit="deg/s" start="180"/></ScalarVariable>
    <!-- 18 --><ScalarVariable name="unload_time_s" valueReference="18" causality="parameter" variability="fixed" initial="exact"><Real unit="s" start="0.1"/></ScalarVariable>
    <!-- 19 --><ScalarVariable name="seed" valueReference="30" causality="parameter" variability="fixed" initial="exact" description="seed of the part scatter"><Integer start="0"/></ScalarVariable>
    <!-- 20 --><ScalarVariable name="part_index" valueReference="31" causality="parameter" variability="fixed" initial="exact" description="part number: the scatter is drawn from (seed, part_index)"><Integer start="0" min="0"/></ScalarVariable>
    <!-- 21 --><ScalarVariable name="machine_ideal" valueReference="40" causality="parameter" variability="fixed" initial="exact" description="true: no machine effects and no scatter (the numerical process model)"><Boolean start="false"/></ScalarVariable>
    <!-- 22 --><ScalarVariable name="feed_mm" valueReference="50" causality="input" variability="continuous" description="wire fed before the bend"><Real unit="mm" start="0"/></ScalarVariable>
    <!-- 23 --><ScalarVariable name="rotation_deg" valueReference="51" causality="input" variability="continuous" description="rotation of the wire about its axis before the bend"><Real unit="deg" start="0"/></ScalarVariable>
    <!-- 24 --><ScalarVariable name="bend_deg" valueReference="52" causality="input" variability="continuous" description="commanded die angle (bending parameter u)"><Real unit="deg" start="0"/></ScalarVariable>
    <!-- 25 --><ScalarVariable name="die_radius_mm" valueReference="53" causality="input" variability="continuous" description="bending die radius (inner radius of the bend)"><Real unit="mm" start="4"/></ScalarVariable>
    <!-- 26 --><ScalarVariable name="bend_axis" valueReference="60" causality="input" variability="discrete" description="0 = bend in height direction, 1 = in width direction"><Integer start="0" min="0" max="1"/></ScalarVariable>
    <!-- 27 --><ScalarVariable name="start" valueReference="70" causality="input" variability="discrete" description="a rising edge starts one bending operation with the current inputs"><Boolean start="false"/></ScalarVariable>
    <!-- 28 --><ScalarVariable name="busy" valueReference="80" causality="output" variability="discrete" initial="calculated" description="an operation is running"><Boolean/></ScalarVariable>
    <!-- 29 --><ScalarVariable name="ops_done" valueReference="81" causality="output" variability="discrete" initial="calculated" description="operations finished since the last reset"><Integer/></ScalarVariable>
    <!-- 30 --><ScalarVariable name="phase" valueReference="82" causality="output" variability="discrete" initial="calculated" description="0 idle, 1 feed, 2 rotate, 3 bend, 4 unload, 5 die return"><Integer/></ScalarVariable>
    <!-- 31 --><ScalarVariable name="die_angle_deg" valueReference="90" causality="output" variability="continuous" initial="calculated" description="die angle (encoder)"><Real unit="deg"/></ScalarVariable>
    <!-- 32 --><ScalarVariable name="moment_nm" valueReference="91" causality="output" variability="continuous" initial="calculated" description="bending moment now"><Real unit="N.m"/></ScalarVariable>
    <!-- 33 --><ScalarVariable name="final_angle_deg" valueReference="92" causality="output" variability="discrete" initial="calculated" description="angle after springback of the last finished operation"><Real unit="deg"/></ScalarVariable>
    <!-- 34 --><ScalarVariable name="springback_deg" valueReference="93" causality="output" variability="discrete" initial="calculated" description="bend_deg - final_angle_deg of the last finished operation"><Real unit="deg"/></ScalarVariable>
    <!-- 35 --><ScalarVariable name="final_radius_mm" valueReference="94" causality="output" variability="discrete" initial="calculated" description="centerline radius after springback (arc length kept)"><Real unit="mm"/></ScalarVariable>
    <!-- 36 --><ScalarVariable name="cycle_time_s" valueReference="95" causality="output" variability="discrete" initial="calculated" description="duration of the last finished operation"><Real unit="s"/></ScalarVariable>
    <!-- 37 --><ScalarVariable name="peak_moment_nm" valueReference="96" causality="output" variability="discrete" initial="calculated" description="fully developed bending moment of the last finished operation"><Real unit="N.m"/></ScalarVariable>
    <!-- 38 --><ScalarVariable name="loaded_angle_deg" valueReference="97" causality="output" variability="discrete" initial="calculated" description="arc angle wrapped under load in the last finished operation"><Real unit="deg"/></ScalarVariable>
    <!-- 39 --><ScalarVariable name="part_youngs_modulus_gpa" valueReference="98" causality="output" variability="discrete" initial="calculated" description="Young's modulus of this part (after scatter)"><Real unit="GPa"/></ScalarVariable>
    <!-- 40 --><ScalarVariable name="part_swift_k_mpa" valueReference="99" causality="output" variability="discrete" initial="calculated" description="Swift K of this part (after scatter)"><Real unit="MPa"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="28"/>
      <Unknown index="29"/>
      <Unknown index="30"/>
      <Unknown index="31"/>
      <Unknown index="32"/>
      <Unknown index="33"/>
      <Unknown index="34"/>
      <Unknown index="35"/>
      <Unknown index="36"/>
      <Unknown index="37"/>
      <Unknown index="38"/>
      <Unknown index="39"/>
      <Unknown index="40"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="28"/>
      <Unknown index="29"/>
      <Unknown index="30"/>
      <Unknown index="31"/>
      <Unknown index="32"/>
      <Unknown index="33"/>
      <Unknown index="34"/>
      <Unknown index="35"/>
      <Unknown index="36"/>
      <Unknown index="37"/>
      <Unknown index="38"/>
      <Unknown index="39"/>
      <Unknown index="40"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
