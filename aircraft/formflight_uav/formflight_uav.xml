<?xml version="1.0"?>
<!--
  formflight_uav: an original JSBSim model of a small (13.5 kg) Aerosonde-class fixed-wing UAV, written for the
  formflight project. It is not derived from any other JSBSim model file.

  Licence: MIT (the formflight project's licence). Copyright (c) formflight authors.

  Sources of the numbers (published data; the XML itself is original work):
    * R. W. Beard and T. W. McLain, "Small Unmanned Aircraft: Theory and Practice", Princeton University Press,
      2012, appendix E (Aerosonde UAV): geometry, inertia, stability and control derivatives, quadratic drag
      polar and the sigmoid-blended post-stall lift model.
    * Deliberate changes against the book, documented in aircraft/README.md:
        - mass 13.5 kg (the book's editions give 11-13.5 kg); wing loading 241 N/m^2;
        - stall blending angle alpha0 = 0.24 rad instead of 0.47 rad, so CLmax = 1.20 at alpha = 11.1 deg
          (the book's alpha0 gives an unrealistic CLmax of about 2.4);
        - post-stall drag blended to a flat plate CDp + 2 sin^2(alpha) with the same sigmoid;
        - the motor/propeller model is replaced by a smooth, monotonic thrust force
          T = 160 N * throttle * (1 - V/100 m/s): a propeller table windmills at part throttle and JSBSim's trim
          cannot handle it (see shared docs, JSBSim issue 1440). Static thrust/weight = 1.2.
        - control surfaces limited to +-30 deg with 300 deg/s rate limits;
        - a speed brake (split flaperons), dCD = 0.12 at full deployment (fcs/speedbrake-cmd-norm 0..1), so the
          aircraft can decelerate at about 0.6 g at 40 m/s instead of 0.18 g with idle thrust.
  Sign conventions (Beard & McLain): +elevator = trailing edge down = nose down; +aileron = roll right;
  +rudder = yaw left. The autopilot reads these from aircraft/formflight_uav/autopilot.toml.
  Coordinates: JSBSim structural frame (x aft, y right, z up) in metres; CG, aero reference point and
  thrust line coincide, so the book's moment coefficients apply about the CG.
-->
<fdm_config name="formflight_uav" version="2.0" release="BETA"
            xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
            xsi:noNamespaceSchemaLocation="http://jsbsim.sourceforge.net/JSBSim.xsd">

 <fileheader>
  <author> formflight authors </author>
  <filecreationdate> 2026-12-13 </filecreationdate>
  <version> 1.0 </version>
  <description> Small Aerosonde-class fixed-wing UAV (13.5 kg, 2.9 m span) for formation-flight studies </description>
  <license licenseName="MIT" licenseURL="https://opensource.org/licenses/MIT"/>
  <reference refID="BeardMcLain2012" author="R. W. Beard, T. W. McLain"
             title="Small Unmanned Aircraft: Theory and Practice, appendix E" date="2012"/>
 </fileheader>

 <metrics>
  <wingarea unit="M2"> 0.55 </wingarea>
  <wingspan unit="M"> 2.8956 </wingspan>
  <chord unit="M"> 0.18994 </chord>
  <htailarea unit="M2"> 0.10 </htailarea>
  <htailarm unit="M"> 1.00 </htailarm>
  <vtailarea unit="M2"> 0.05 </vtailarea>
  <vtailarm unit="M"> 1.00 </vtailarm>
  <location name="AERORP" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
  <location name="EYEPOINT" unit="M"> <x> -0.3 </x> <y> 0.0 </y> <z> 0.05 </z> </location>
  <location name="VRP" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
 </metrics>

 <mass_balance negated_crossproduct_inertia="false">
  <!-- Beard & McLain app. E: Jx, Jy, Jz, Jxz (kg m^2); get_J() returns -ixz off-diagonal, matching the book's J -->
  <ixx unit="KG*M2"> 0.8244 </ixx>
  <iyy unit="KG*M2"> 1.135 </iyy>
  <izz unit="KG*M2"> 1.759 </izz>
  <ixz unit="KG*M2"> 0.1204 </ixz>
  <emptywt unit="KG"> 13.5 </emptywt>
  <location name="CG" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
 </mass_balance>

 <ground_reactions>
  <!-- structure points only (no landing gear): touching the ground is a fault for formflight -->
  <contact type="STRUCTURE" name="NOSE">
   <location unit="M"> <x> -0.8 </x> <y> 0.0 </y> <z> -0.15 </z> </location>
   <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
   <spring_coeff unit="N/M"> 3000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
  </contact>
  <contact type="STRUCTURE" name="TAIL">
   <location unit="M"> <x> 1.0 </x> <y> 0.0 </y> <z> -0.10 </z> </location>
   <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
   <spring_coeff unit="N/M"> 3000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
  </contact>
  <contact type="STRUCTURE" name="LEFT_WINGTIP">
   <location unit="M"> <x> 0.0 </x> <y> -1.45 </y> <z> 0.0 </z> </location>
   <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
   <spring_coeff unit="N/M"> 3000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
  </contact>
  <contact type="STRUCTURE" name="RIGHT_WINGTIP">
   <location unit="M"> <x> 0.0 </x> <y> 1.45 </y> <z> 0.0 </z> </location>
   <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
   <spring_coeff unit="N/M"> 3000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
  </contact>
 </ground_reactions>

 <external_reactions>
  <!-- Thrust along the body x axis (forward; the direction is in body axes) through the CG: T = 160 N * throttle * max(0, 1 - V / 100 m/s).
       35.969 lbf = 160 N; 328.084 ft/s = 100 m/s. Smooth and monotonic in throttle and airspeed, so trim converges. -->
  <force name="thrust" frame="BODY">
   <function>
    <product>
     <property> fcs/throttle-pos-norm </property>
     <value> 35.969 </value>
     <max>
      <value> 0.0 </value>
      <difference>
       <value> 1.0 </value>
       <quotient> <property> velocities/vt-fps </property> <value> 328.084 </value> </quotient>
      </difference>
     </max>
    </product>
   </function>
   <location unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
   <direction> <x> 1.0 </x> <y> 0.0 </y> <z> 0.0 </z> </direction>
  </force>
 </external_reactions>

 <propulsion>
  <!-- A zero-power engine so that JSBSim creates the throttle channel (fcs/throttle-cmd-norm -> fcs/throttle-pos-norm)
       that the trim adjusts; the thrust itself is the external force above. -->
  <engine file="formflight_dummy">
   <thruster file="formflight_direct">
    <location unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
    <orient unit="DEG"> <pitch> 0.0 </pitch> <roll> 0.0 </roll> <yaw> 0.0 </yaw> </orient>
   </thruster>
  </engine>
 </propulsion>

 <flight_control name="FCS: formflight_uav">
  <channel name="Pitch">
   <summer name="fcs/pitch-trim-sum">
    <input> fcs/elevator-cmd-norm </input>
    <input> fcs/pitch-trim-cmd-norm </input>
    <clipto> <min> -1 </min> <max> 1 </max> </clipto>
   </summer>
   <aerosurface_scale name="fcs/elevator-control">
    <input> fcs/pitch-trim-sum </input>
    <range> <min> -0.5236 </min> <max> 0.5236 </max> </range>
   </aerosurface_scale>
   <actuator name="fcs/elevator-actuator">
    <input> fcs/elevator-control </input>
    <rate_limit> 5.236 </rate_limit>
    <clipto> <min> -0.5236 </min> <max> 0.5236 </max> </clipto>
    <output> fcs/elevator-pos-rad </output>
   </actuator>
  </channel>
  <channel name="Roll">
   <summer name="fcs/roll-trim-sum">
    <input> fcs/aileron-cmd-norm </input>
    <input> fcs/roll-trim-cmd-norm </input>
    <clipto> <min> -1 </min> <max> 1 </max> </clipto>
   </summer>
   <aerosurface_scale name="fcs/aileron-control">
    <input> fcs/roll-trim-sum </input>
    <range> <min> -0.5236 </min> <max> 0.5236 </max> </range>
   </aerosurface_scale>
   <actuator name="fcs/aileron-actuator">
    <input> fcs/aileron-control </input>
    <rate_limit> 5.236 </rate_limit>
    <clipto> <min> -0.5236 </min> <max> 0.5236 </max> </clipto>
    <output> fcs/left-aileron-pos-rad </output>
   </actuator>
  </channel>
  <channel name="Yaw">
   <summer name="fcs/yaw-trim-sum">
    <input> fcs/rudder-cmd-norm </input>
    <input> fcs/yaw-trim-cmd-norm </input>
    <clipto> <min> -1 </min> <max> 1 </max> </clipto>
   </summer>
   <aerosurface_scale name="fcs/rudder-control">
    <input> fcs/yaw-trim-sum </input>
    <range> <min> -0.5236 </min> <max> 0.5236 </max> </range>
   </aerosurface_scale>
   <actuator name="fcs/rudder-actuator">
    <input> fcs/rudder-control </input>
    <rate_limit> 5.236 </rate_limit>
    <clipto> <min> -0.5236 </min> <max> 0.5236 </max> </clipto>
    <output> fcs/rudder-pos-rad </output>
   </actuator>
  </channel>
  <channel name="Speedbrake">
   <!-- split flaperons ("crow") used as a drag device: the autopilot's only way to decelerate faster than drag -->
   <actuator name="fcs/speedbrake-actuator">
    <input> fcs/speedbrake-cmd-norm </input>
    <rate_limit> 2.0 </rate_limit>
    <clipto> <min> 0 </min> <max> 1 </max> </clipto>
    <output> fcs/speedbrake-pos-norm </output>
   </actuator>
  </channel>
  <channel name="Drag">
   <fcs_function name="fcs/elevator-abs-rad">
    <function> <abs> <property> fcs/elevator-pos-rad </property> </abs> </function>
   </fcs_function>
  </channel>
 </flight_control>

 <aerodynamics>
  <!-- The trim searches alpha inside these limits; above the CL peak (11.1 deg) lift falls, so the upper limit keeps
       the trim's bracketing on the monotonic part of CL(alpha). -->
  <alphalimits unit="DEG"> <min> -6.0 </min> <max> 10.5 </max> </alphalimits>
  <!-- Beard & McLain app. E; CL and CD tables generated from the book's formulas (CL0 0.23, CLalpha 5.61,
       M 50, alpha0 0.24 rad; CDp 0.043, e 0.9, AR = b^2/S) on an alpha grid in rad. CLmax = 1.205 at alpha = 11.1 deg. -->
  <axis name="LIFT">
   <function name="aero/force/lift_alpha">
    <description> Lift due to alpha (sigmoid-blended linear and flat-plate lift) </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
     <table>
      <independentVar lookup="row"> aero/alpha-rad </independentVar>
      <tableData>
       -0.500  -0.40343
       -0.450  -0.34077
       -0.400  -0.27993
       -0.350  -0.22706
       -0.300  -0.22786
       -0.280  -0.28913
       -0.260  -0.42381
       -0.240  -0.61308
       -0.220  -0.75913
       -0.200  -0.79489
       -0.180  -0.74581
       -0.160  -0.65649
       -0.140  -0.55194
       -0.120  -0.44217
       -0.100  -0.33072
       -0.080  -0.21873
       -0.060  -0.10659
       -0.040   0.00560
       -0.020   0.11780
        0.000   0.23000
        0.020   0.34219
        0.040   0.45438
        0.060   0.56653
        0.080   0.67858
        0.100   0.79030
        0.120   0.90104
        0.140   1.00886
        0.160   1.10822
        0.180   1.18399
        0.200   1.20006
        0.220   1.09541
        0.240   0.84308
        0.260   0.54752
        0.280   0.34396
        0.300   0.24968
        0.350   0.22893
        0.400   0.28009
        0.450   0.34079
        0.500   0.40343
        0.550   0.46582
        0.600   0.52627
        0.650   0.58313
        0.700   0.63484
        0.750   0.67993
        0.800   0.71705
      </tableData>
     </table>
    </product>
   </function>
   <function name="aero/force/lift_q">
    <description> Lift due to pitch rate, CLq = 7.95 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
     <property> aero/ci2vel </property> <property> velocities/q-aero-rad_sec </property> <value> 7.95 </value>
    </product>
   </function>
   <function name="aero/force/lift_de">
    <description> Lift due to elevator, CLde = 0.13 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
     <property> fcs/elevator-pos-rad </property> <value> 0.13 </value>
    </product>
   </function>
  </axis>

  <axis name="DRAG">
   <function name="aero/force/drag_alpha">
    <description> Drag polar CD(alpha) </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
     <table>
      <independentVar lookup="row"> aero/alpha-rad </independentVar>
      <tableData>
       -0.500   0.50270
       -0.450   0.42138
       -0.400   0.34622
       -0.350   0.27748
       -0.300   0.21170
       -0.280   0.18251
       -0.260   0.14905
       -0.240   0.11396
       -0.220   0.08572
       -0.200   0.06867
       -0.180   0.05948
       -0.160   0.05407
       -0.140   0.05037
       -0.120   0.04762
       -0.100   0.04556
       -0.080   0.04411
       -0.060   0.04326
       -0.040   0.04300
       -0.020   0.04332
        0.000   0.04423
        0.020   0.04572
        0.040   0.04779
        0.060   0.05045
        0.080   0.05369
        0.100   0.05752
        0.120   0.06195
        0.140   0.06702
        0.160   0.07288
        0.180   0.08001
        0.200   0.08976
        0.220   0.10498
        0.240   0.12833
        0.260   0.15742
        0.280   0.18651
        0.300   0.21341
        0.350   0.27766
        0.400   0.34624
        0.450   0.42138
        0.500   0.50270
        0.550   0.58940
        0.600   0.68064
        0.650   0.77550
        0.700   0.87303
        0.750   0.97226
        0.800   1.07220
      </tableData>
     </table>
    </product>
   </function>
   <function name="aero/force/drag_beta">
    <description> Sideslip drag (small; keeps the side-slipping aircraft from being free of drag) </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
     <property> aero/beta-rad </property> <property> aero/beta-rad </property> <value> 0.2 </value>
    </product>
   </function>
   <function name="aero/force/drag_speedbrake">
    <description> Drag of the deployed speed brake, dCD = 0.12 at full deflection (formflight assumption) </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
     <property> fcs/speedbrake-pos-norm </property> <value> 0.12 </value>
    </product>
   </function>
   <function name="aero/force/drag_de">
    <description> Drag due to |elevator|, CDde = 0.0135 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
     <property> fcs/elevator-abs-rad </property> <value> 0.0135 </value>
    </product>
   </function>
  </axis>

  <axis name="SIDE">
   <function name="aero/force/side_beta">
    <description> CYbeta = -0.98 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
     <property> aero/beta-rad </property> <value> -0.98 </value>
    </product>
   </function>
   <function name="aero/force/side_da">
    <description> CYda = 0.075 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
     <property> fcs/left-aileron-pos-rad </property> <value> 0.075 </value>
    </product>
   </function>
   <function name="aero/force/side_dr">
    <description> CYdr = 0.19 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
     <property> fcs/rudder-pos-rad </property> <value> 0.19 </value>
    </product>
   </function>
  </axis>

  <axis name="ROLL">
   <function name="aero/moment/roll_beta">
    <description> Clbeta = -0.13 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/bw-ft </property>
     <property> aero/beta-rad </property> <value> -0.13 </value>
    </product>
   </function>
   <function name="aero/moment/roll_p">
    <description> Clp = -0.51 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/bw-ft </property>
     <property> aero/bi2vel </property> <property> velocities/p-aero-rad_sec </property> <value> -0.51 </value>
    </product>
   </function>
   <function name="aero/moment/roll_r">
    <description> Clr = 0.25 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/bw-ft </property>
     <property> aero/bi2vel </property> <property> velocities/r-aero-rad_sec </property> <value> 0.25 </value>
    </product>
   </function>
   <function name="aero/moment/roll_da">
    <description> Clda = 0.17 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/bw-ft </property>
     <property> fcs/left-aileron-pos-rad </property> <value> 0.17 </value>
    </product>
   </function>
   <function name="aero/moment/roll_dr">
    <description> Cldr = 0.0024 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/bw-ft </property>
     <property> fcs/rudder-pos-rad </property> <value> 0.0024 </value>
    </product>
   </function>
  </axis>

  <axis name="PITCH">
   <function name="aero/moment/pitch_0">
    <description> Cm0 = 0.0135 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/cbarw-ft </property>
     <value> 0.0135 </value>
    </product>
   </function>
   <function name="aero/moment/pitch_alpha">
    <description> Cmalpha = -2.74 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/cbarw-ft </property>
     <property> aero/alpha-rad </property> <value> -2.74 </value>
    </product>
   </function>
   <function name="aero/moment/pitch_q">
    <description> Cmq = -38.21 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/cbarw-ft </property>
     <property> aero/ci2vel </property> <property> velocities/q-aero-rad_sec </property> <value> -38.21 </value>
    </product>
   </function>
   <function name="aero/moment/pitch_de">
    <description> Cmde = -0.99 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/cbarw-ft </property>
     <property> fcs/elevator-pos-rad </property> <value> -0.99 </value>
    </product>
   </function>
  </axis>

  <axis name="YAW">
   <function name="aero/moment/yaw_beta">
    <description> Cnbeta = 0.073 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/bw-ft </property>
     <property> aero/beta-rad </property> <value> 0.073 </value>
    </product>
   </function>
   <function name="aero/moment/yaw_p">
    <description> Cnp = 0.069 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/bw-ft </property>
     <property> aero/bi2vel </property> <property> velocities/p-aero-rad_sec </property> <value> 0.069 </value>
    </product>
   </function>
   <function name="aero/moment/yaw_r">
    <description> Cnr = -0.095 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/bw-ft </property>
     <property> aero/bi2vel </property> <property> velocities/r-aero-rad_sec </property> <value> -0.095 </value>
    </product>
   </function>
   <function name="aero/moment/yaw_da">
    <description> Cnda = -0.011 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/bw-ft </property>
     <property> fcs/left-aileron-pos-rad </property> <value> -0.011 </value>
    </product>
   </function>
   <function name="aero/moment/yaw_dr">
    <description> Cndr = -0.069 </description>
    <product>
     <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/bw-ft </property>
     <property> fcs/rudder-pos-rad </property> <value> -0.069 </value>
    </product>
   </function>
  </axis>
 </aerodynamics>
</fdm_config>
