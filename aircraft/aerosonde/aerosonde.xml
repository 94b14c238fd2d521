<?xml version="1.0"?>
<!--
  Aerosonde-class fixed-wing UAV for JSBSim, written for the fwformation project.

  Airframe data (mass, inertia, geometry, every aerodynamic derivative and the
  stall blend) are the Aerosonde parameters of
    R. W. Beard and T. W. McLain, "Small Unmanned Aircraft: Theory and
    Practice", Princeton University Press, 2012, chapter 4 and Appendix E.
  The force/moment build-up is the book's eqs. 4.6-4.15 (stall blend 4.9-4.10),
  with the book's LINEAR drag coefficient C_D(alpha) = C_D0 + C_D_alpha alpha.
  Propulsion (electric motor + 20 in propeller) is NOT from the book; it is
  sized by us, see Engines/ and ../README.md.

  Conventions (all equal to Beard & McLain's):
    fcs/elevator-pos-rad  = delta_e, +  = trailing edge down -> nose DOWN (Cm_de < 0)
    fcs/aileron-pos-rad   = delta_a, +  = right TE up / left TE down -> right wing DOWN (p > 0)
    fcs/rudder-pos-rad    = delta_r, +  = trailing edge LEFT -> nose LEFT (r < 0, Cn_dr < 0)
                            (also JSBSim's own sign; FlightGear negates its pedal input)
  Commands the user writes (norm, -1..1, pos-rad = 0.7854 * clip(cmd + trim)):
    fcs/elevator-cmd-norm + fcs/pitch-trim-cmd-norm -> elevator
    fcs/aileron-cmd-norm  + fcs/roll-trim-cmd-norm  -> aileron
    fcs/rudder-cmd-norm   + fcs/yaw-trim-cmd-norm   -> rudder
    fcs/throttle-cmd-norm (0..1)                    -> motor power fraction
  Aerodynamic reference point = CG, so the book's moment coefficients (about
  the CG) are used unchanged.
-->
<fdm_config name="aerosonde" version="2.0" release="BETA"
            xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
            xsi:noNamespaceSchemaLocation="http://jsbsim.sourceforge.net/JSBSim.xsd">

  <fileheader>
    <author> fwformation project </author>
    <filecreationdate> 2025-01-01 </filecreationdate>
    <version> 1.0 </version>
    <description> Aerosonde-class small UAV (Beard and McLain 2012 data), electric propulsion sized by us </description>
    <reference refID="BM2012" author="R. W. Beard, T. W. McLain"
               title="Small Unmanned Aircraft: Theory and Practice, Princeton University Press, ch. 4 and App. E"
               date="2012"/>
    <reference refID="JSBSIM" author="J. S. Berndt et al." title="JSBSim Reference Manual" date="2011"/>
  </fileheader>

  <!-- ================================================================ -->
  <metrics>
    <wingarea  unit="M2"> 0.55    </wingarea>   <!-- S      [BM2012] -->
    <wingspan  unit="M">  2.8956  </wingspan>   <!-- b      [BM2012] -->
    <chord     unit="M">  0.18994 </chord>      <!-- c      [BM2012] -->
    <!-- Structural frame: x aft from the nose, y right, z up (JSBSim). -->
    <location name="AERORP" unit="M">
      <x> 0.60 </x> <y> 0.0 </y> <z> 0.0 </z>   <!-- = CG: book moments are about the CG -->
    </location>
    <location name="EYEPOINT" unit="M">
      <x> 0.20 </x> <y> 0.0 </y> <z> 0.05 </z>
    </location>
    <location name="VRP" unit="M">
      <x> 0.60 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
  </metrics>

  <!-- ================================================================ -->
  <!-- Beard & McLain's Jxz = +0.1204 kg m^2 is the standard integral
       Jxz = int(x z dm) (inertia tensor element -Jxz).  The product x*z is the
       same in JSBSim's structural frame (x aft, z up) as in body axes (x fwd,
       z down), so with negated_crossproduct_inertia="false" JSBSim takes
       ixz = int(x z dm) = +0.1204 and builds J = [[Jx,0,-Jxz],[0,Jy,0],[-Jxz,0,Jz]].
       (Checked by tools/check_aircraft.py via FGMassBalance.get_J().) -->
  <mass_balance negated_crossproduct_inertia="false">
    <ixx unit="KG*M2"> 0.8244 </ixx>              <!-- Jx  [BM2012] -->
    <iyy unit="KG*M2"> 1.135  </iyy>              <!-- Jy  [BM2012] -->
    <izz unit="KG*M2"> 1.759  </izz>              <!-- Jz  [BM2012] -->
    <ixy unit="KG*M2"> 0.0    </ixy>
    <ixz unit="KG*M2"> 0.1204 </ixz>              <!-- Jxz [BM2012] -->
    <iyz unit="KG*M2"> 0.0    </iyz>
    <emptywt unit="KG"> 13.5 </emptywt>           <!-- m   [BM2012]; electric: no fuel -->
    <location name="CG" unit="M">
      <x> 0.60 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
  </mass_balance>

  <!-- ================================================================ -->
  <!-- Tricycle BOGEY contacts only so that the model loads and can sit on
       the ground; the project flies it in the air (100 m and up). -->
  <ground_reactions>
    <contact type="BOGEY" name="NOSE">
      <location unit="M"> <x> 0.25 </x> <y> 0.0 </y> <z> -0.25 </z> </location>
      <static_friction>  0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 150 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="LEFT_MAIN">
      <location unit="M"> <x> 0.70 </x> <y> -0.35 </y> <z> -0.25 </z> </location>
      <static_friction>  0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 150 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="RIGHT_MAIN">
      <location unit="M"> <x> 0.70 </x> <y> 0.35 </y> <z> -0.25 </z> </location>
      <static_friction>  0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 150 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
  </ground_reactions>

  <!-- ================================================================ -->
  <!-- Pusher electric motor on the thrust line through the CG (no thrust
       pitching moment).  Sized by us, not from [BM2012]. -->
  <propulsion>
    <engine file="aerosonde_motor">
      <!-- (JSBSim uses only the thruster's location/orientation) -->
      <thruster file="aerosonde_prop">
        <sense> 1 </sense>
        <location unit="M"> <x> 1.15 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
        <orient unit="DEG"> <roll> 0.0 </roll> <pitch> 0.0 </pitch> <yaw> 0.0 </yaw> </orient>
      </thruster>
    </engine>
  </propulsion>

  <!-- ================================================================ -->
  <!-- Surfaces: pos-rad = actuator( 0.7854 * clip(cmd + trim, -1, 1) ).
       0.7854 rad = 45 deg full throw; actuator rate limit 5.236 rad/s
       (300 deg/s).  Same numbers as aerosonde.yaml. -->
  <flight_control name="aerosonde_fcs">

    <channel name="Pitch">
      <summer name="fcs/elevator-sum-norm">
        <input> fcs/elevator-cmd-norm </input>
        <input> fcs/pitch-trim-cmd-norm </input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <pure_gain name="fcs/elevator-cmd-rad">
        <input> fcs/elevator-sum-norm </input>
        <gain> 0.785398 </gain>
      </pure_gain>
      <actuator name="fcs/elevator-actuator">
        <input> fcs/elevator-cmd-rad </input>
        <rate_limit> 5.235988 </rate_limit>
        <clipto> <min> -0.785398 </min> <max> 0.785398 </max> </clipto>
        <output> fcs/elevator-pos-rad </output>
      </actuator>
      <pure_gain name="fcs/elevator-pos-norm-gain">
        <input> fcs/elevator-pos-rad </input>
        <gain> 1.273240 </gain>
        <output> fcs/elevator-pos-norm </output>
      </pure_gain>
    </channel>

    <channel name="Roll">
      <summer name="fcs/aileron-sum-norm">
        <input> fcs/aileron-cmd-norm </input>
        <input> fcs/roll-trim-cmd-norm </input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <pure_gain name="fcs/aileron-cmd-rad">
        <input> fcs/aileron-sum-norm </input>
        <gain> 0.785398 </gain>
      </pure_gain>
      <actuator name="fcs/aileron-actuator">
        <input> fcs/aileron-cmd-rad </input>
        <rate_limit> 5.235988 </rate_limit>
        <clipto> <min> -0.785398 </min> <max> 0.785398 </max> </clipto>
        <output> fcs/aileron-pos-rad </output>
      </actuator>
      <!-- For display only: left aileron TE down for positive delta_a. -->
      <pure_gain name="fcs/left-aileron-gain">
        <input> fcs/aileron-pos-rad </input>
        <gain> 1.0 </gain>
        <output> fcs/left-aileron-pos-rad </output>
      </pure_gain>
      <pure_gain name="fcs/right-aileron-gain">
        <input> fcs/aileron-pos-rad </input>
        <gain> -1.0 </gain>
        <output> fcs/right-aileron-pos-rad </output>
      </pure_gain>
    </channel>

    <channel name="Yaw">
      <summer name="fcs/rudder-sum-norm">
        <input> fcs/rudder-cmd-norm </input>
        <input> fcs/yaw-trim-cmd-norm </input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <pure_gain name="fcs/rudder-cmd-rad">
        <input> fcs/rudder-sum-norm </input>
        <gain> 0.785398 </gain>
      </pure_gain>
      <actuator name="fcs/rudder-actuator">
        <input> fcs/rudder-cmd-rad </input>
        <rate_limit> 5.235988 </rate_limit>
        <clipto> <min> -0.785398 </min> <max> 0.785398 </max> </clipto>
        <output> fcs/rudder-pos-rad </output>
      </actuator>
      <pure_gain name="fcs/rudder-pos-norm-gain">
        <input> fcs/rudder-pos-rad </input>
        <gain> 1.273240 </gain>
        <output> fcs/rudder-pos-norm </output>
      </pure_gain>
    </channel>

    <channel name="Throttle">
      <!-- JSBSim's electric engine scales power by throttle-pos without a
           limit, so clip the command to 0..1 here. -->
      <pure_gain name="fcs/throttle-clip">
        <input> fcs/throttle-cmd-norm </input>
        <gain> 1.0 </gain>
        <clipto> <min> 0 </min> <max> 1 </max> </clipto>
        <output> fcs/throttle-pos-norm </output>
      </pure_gain>
    </channel>

  </flight_control>

  <!-- ================================================================ -->
  <!-- Aerodynamics, [BM2012] eqs. 4.6-4.15 with the Aerosonde coefficients.
       Coefficients are computed as aero/coefficient/C* properties, then each
       axis is qbar*S*C (forces) or qbar*S*{b|c}*C (moments).
       JSBSim: DRAG / SIDE / LIFT are wind axes and expect +drag, +lift
       (negated internally); SIDE is + to the right; ROLL / PITCH / YAW are
       body-axis moments about AERORP (= CG here).
       Nondimensional rates: aero/ci2vel = c/(2V), aero/bi2vel = b/(2V). -->
  <aerodynamics>

    <!-- Used by the trimmer as the alpha search interval. -->
    <alphalimits unit="DEG">
      <min> -5.0 </min>
      <max> 20.0 </max>
    </alphalimits>

    <!-- Stall blend, [BM2012] eq. 4.10, M = 50, alpha0 = 0.47 rad:
         sigma = (1 + e^-M(a-a0) + e^M(a+a0)) / ((1 + e^-M(a-a0)) (1 + e^M(a+a0))) -->
    <function name="aero/stall/e-minus">
      <description> exp(-M (alpha - alpha0)) </description>
      <exp>
        <product>
          <value> 50.0 </value>
          <difference>
            <value> 0.47 </value>
            <property> aero/alpha-rad </property>
          </difference>
        </product>
      </exp>
    </function>
    <function name="aero/stall/e-plus">
      <description> exp(M (alpha + alpha0)) </description>
      <exp>
        <product>
          <value> 50.0 </value>
          <sum>
            <property> aero/alpha-rad </property>
            <value> 0.47 </value>
          </sum>
        </product>
      </exp>
    </function>
    <function name="aero/stall/sigma">
      <description> stall blending function sigma(alpha), 0 attached, 1 stalled </description>
      <quotient>
        <sum>
          <value> 1.0 </value>
          <property> aero/stall/e-minus </property>
          <property> aero/stall/e-plus </property>
        </sum>
        <product>
          <sum> <value> 1.0 </value> <property> aero/stall/e-minus </property> </sum>
          <sum> <value> 1.0 </value> <property> aero/stall/e-plus </property> </sum>
        </product>
      </quotient>
    </function>

    <!-- C_L(alpha) = (1-sigma)(CL0 + CLa alpha) + sigma 2 sign(a) sin^2(a) cos(a)
         [BM2012] eq. 4.9; sign(a) sin^2(a) written as sin(a) |sin(a)|. -->
    <function name="aero/coefficient/CL-alpha">
      <description> static lift coefficient with stall blend </description>
      <sum>
        <product>
          <difference>
            <value> 1.0 </value>
            <property> aero/stall/sigma </property>
          </difference>
          <sum>
            <value> 0.23 </value>                                   <!-- CL0 -->
            <product> <value> 5.61 </value> <property> aero/alpha-rad </property> </product>  <!-- CL_alpha -->
          </sum>
        </product>
        <product>
          <value> 2.0 </value>
          <property> aero/stall/sigma </property>
          <sin> <property> aero/alpha-rad </property> </sin>
          <abs> <sin> <property> aero/alpha-rad </property> </sin> </abs>
          <cos> <property> aero/alpha-rad </property> </cos>
        </product>
      </sum>
    </function>

    <function name="aero/coefficient/CL">
      <description> C_L = CL(alpha) + CL_q c/(2V) q + CL_de de </description>
      <sum>
        <property> aero/coefficient/CL-alpha </property>
        <product> <value> 7.95 </value> <property> aero/ci2vel </property> <property> velocities/q-aero-rad_sec </property> </product>  <!-- CL_q -->
        <product> <value> 0.13 </value> <property> fcs/elevator-pos-rad </property> </product>   <!-- CL_delta_e -->
      </sum>
    </function>

    <!-- Linear drag of [BM2012] (C_D0 + C_D_alpha alpha), not the parabolic
         alternative: with the book's C_D_p = 0 the parabolic form gives an
         unrealistic L/D of ~70.  Valid only below stall. -->
    <function name="aero/coefficient/CD">
      <description> C_D = CD0 + CD_a alpha + CD_q c/(2V) q + CD_de de </description>
      <sum>
        <value> 0.043 </value>                                                                    <!-- CD0 -->
        <product> <value> 0.030 </value> <property> aero/alpha-rad </property> </product>        <!-- CD_alpha -->
        <product> <value> 0.0 </value> <property> aero/ci2vel </property> <property> velocities/q-aero-rad_sec </property> </product>  <!-- CD_q -->
        <product> <value> 0.0135 </value> <property> fcs/elevator-pos-rad </property> </product> <!-- CD_delta_e -->
      </sum>
    </function>

    <function name="aero/coefficient/Cm">
      <description> C_m = Cm0 + Cm_a alpha + Cm_q c/(2V) q + Cm_de de </description>
      <sum>
        <value> 0.0135 </value>                                                                   <!-- Cm0 -->
        <product> <value> -2.74 </value> <property> aero/alpha-rad </property> </product>        <!-- Cm_alpha -->
        <product> <value> -38.21 </value> <property> aero/ci2vel </property> <property> velocities/q-aero-rad_sec </property> </product>  <!-- Cm_q -->
        <product> <value> -0.99 </value> <property> fcs/elevator-pos-rad </property> </product>  <!-- Cm_delta_e -->
      </sum>
    </function>

    <function name="aero/coefficient/CY">
      <description> C_Y = CY0 + CY_b beta + (CY_p p + CY_r r) b/(2V) + CY_da da + CY_dr dr </description>
      <sum>
        <value> 0.0 </value>                                                                      <!-- CY0 -->
        <product> <value> -0.98 </value> <property> aero/beta-rad </property> </product>         <!-- CY_beta -->
        <product> <value> 0.0 </value> <property> aero/bi2vel </property> <property> velocities/p-aero-rad_sec </property> </product>  <!-- CY_p -->
        <product> <value> 0.0 </value> <property> aero/bi2vel </property> <property> velocities/r-aero-rad_sec </property> </product>  <!-- CY_r -->
        <product> <value> 0.075 </value> <property> fcs/aileron-pos-rad </property> </product>   <!-- CY_delta_a -->
        <product> <value> 0.19 </value> <property> fcs/rudder-pos-rad </property> </product>     <!-- CY_delta_r -->
      </sum>
    </function>

    <function name="aero/coefficient/Cl">
      <description> C_l = Cl0 + Cl_b beta + (Cl_p p + Cl_r r) b/(2V) + Cl_da da + Cl_dr dr </description>
      <sum>
        <value> 0.0 </value>                                                                      <!-- Cl0 -->
        <product> <value> -0.13 </value> <property> aero/beta-rad </property> </product>         <!-- Cl_beta -->
        <product> <value> -0.51 </value> <property> aero/bi2vel </property> <property> velocities/p-aero-rad_sec </property> </product>  <!-- Cl_p -->
        <product> <value> 0.25 </value> <property> aero/bi2vel </property> <property> velocities/r-aero-rad_sec </property> </product>   <!-- Cl_r -->
        <product> <value> 0.17 </value> <property> fcs/aileron-pos-rad </property> </product>    <!-- Cl_delta_a -->
        <product> <value> 0.0024 </value> <property> fcs/rudder-pos-rad </property> </product>  <!-- Cl_delta_r -->
      </sum>
    </function>

    <function name="aero/coefficient/Cn">
      <description> C_n = Cn0 + Cn_b beta + (Cn_p p + Cn_r r) b/(2V) + Cn_da da + Cn_dr dr </description>
      <sum>
        <value> 0.0 </value>                                                                      <!-- Cn0 -->
        <product> <value> 0.073 </value> <property> aero/beta-rad </property> </product>         <!-- Cn_beta -->
        <product> <value> -0.069 </value> <property> aero/bi2vel </property> <property> velocities/p-aero-rad_sec </property> </product>  <!-- Cn_p -->
        <product> <value> -0.095 </value> <property> aero/bi2vel </property> <property> velocities/r-aero-rad_sec </property> </product>  <!-- Cn_r -->
        <product> <value> -0.011 </value> <property> fcs/aileron-pos-rad </property> </product>  <!-- Cn_delta_a -->
        <product> <value> -0.069 </value> <property> fcs/rudder-pos-rad </property> </product>   <!-- Cn_delta_r -->
      </sum>
    </function>

    <axis name="DRAG">
      <function name="aero/force/drag">
        <description> drag force, lbf (positive = rearward along the wind) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/coefficient/CD </property>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/side">
        <description> side force, lbf (positive = right) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/coefficient/CY </property>
        </product>
      </function>
    </axis>

    <axis name="LIFT">
      <function name="aero/force/lift">
        <description> lift force, lbf (positive = up, perpendicular to the wind) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/coefficient/CL </property>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/roll">
        <description> rolling moment, lbf ft (positive = right wing down) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/coefficient/Cl </property>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/pitch">
        <description> pitching moment, lbf ft (positive = nose up) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> aero/coefficient/Cm </property>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/yaw">
        <description> yawing moment, lbf ft (positive = nose right) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/coefficient/Cn </property>
        </product>
      </function>
    </axis>

  </aerodynamics>

</fdm_config>
