<?xml version="1.0"?>
<!--
  The quadrotor of "Learning to Fly via Deep Model-Based Reinforcement Learning" (Becker-Ehmck et al.):
  821 g (640 g frame + 181 g 4S 1400 mAh LiPo), four 1808-2600kv motors with 4-inch tri-blade props,
  X geometry, Betaflight QUAD X motor order, props in.

  Every constant below that is not a mass from the paper is an ESTIMATE, marked "estimate" where it is
  set. Nobody has put this drone on a thrust stand; the values come from public data for nearby parts
  (see ../shared/reference/jsbsim-quadrotor.md) and are chosen to land in the ranges noted there.

  Frames. Locations are in JSBSim's structural frame: X aft, Y right, Z up, metres from the frame's
  geometric centre. Force directions are in the body frame (x forward, y right, z down) or in the local
  frame (north, east, down). Force magnitudes are lbf and moments lbf*ft whatever the element says, so
  every function below computes in SI and converts at the end (1 N = 0.224809 lbf, 1 N m = 0.737562 lbf ft).

  The Python side writes only these inputs (harness/sim.py):
    fcs/motor-cmd-1..4        motor commands in [0, 1], Betaflight order M1..M4
    disturbance/force-*-N     external force (wind, gusts) in the local frame
    cage/*-m                  the cage's walls, from harness/cage.py
    battery/soc-initial, motor/kT, motor/lag-c1, inertia/pointmass-*   per-episode overrides
    motor/health-1..4, battery/resistance-scale, battery/capacity-ah      faults (harness/faults/)
-->
<fdm_config name="flyhil_quad" version="2.0" release="BETA"
            xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
            xsi:noNamespaceSchemaLocation="http://jsbsim.sourceforge.net/JSBSim.xsd">

  <fileheader>
    <author>flyhil</author>
    <description>Paper's 821 g 4-inch quadrotor; motor, battery, drag and contact constants are estimates</description>
  </fileheader>

  <!-- A non-rotating sphere without J2, with GM chosen so that g = 9.80665 m/s^2 at its surface: m g of
       thrust hovers exactly, and the cage frame (harness/cage.py) is a clean local frame at lat 0, lon 0. -->
  <planet name="flyhil local">
    <semimajor_axis unit="M">6371000</semimajor_axis>
    <semiminor_axis unit="M">6371000</semiminor_axis>
    <rotation_rate unit="RAD/SEC">0</rotation_rate>
    <GM unit="FT3/SEC2">1.405694668788104e16</GM>
    <J2>0</J2>
  </planet>

  <metrics>
    <wingarea unit="M2">0.03</wingarea>
    <wingspan unit="M">0.18</wingspan>
    <chord unit="M">0.18</chord>
    <htailarea unit="M2">0</htailarea>
    <htailarm unit="M">0</htailarm>
    <vtailarea unit="M2">0</vtailarea>
    <vtailarm unit="M">0</vtailarm>
    <location name="AERORP" unit="M"> <x>0</x> <y>0</y> <z>0</z> </location>
    <!-- The IMU (ICM-20602 on the flight controller) sits at the frame centre: specific force is read here. -->
    <location name="EYEPOINT" unit="M"> <x>0</x> <y>0</y> <z>0.012</z> </location>
    <location name="VRP" unit="M"> <x>0</x> <y>0</y> <z>0</z> </location>
  </metrics>

  <!-- From the component breakdown in ../flyhil_quad.toml (tests/test_airframe.py recomputes it): the
       empty mass is the 640 g frame; its inertia is the frame's components about their CG plus the
       battery's own box inertia about the battery's centre. JSBSim adds the battery point mass's
       parallel-axis term. Total about the full CG: Ixx 1.358e-3, Iyy 1.593e-3, Izz 2.324e-3 kg m^2. -->
  <mass_balance>
    <ixx unit="KG*M2">0.00114401</ixx>
    <iyy unit="KG*M2">0.00137956</iyy>
    <izz unit="KG*M2">0.00232435</izz>
    <ixy unit="KG*M2">0</ixy>
    <ixz unit="KG*M2">0</ixz>
    <iyz unit="KG*M2">0</iyz>
    <emptywt unit="KG">0.640</emptywt>
    <location name="CG" unit="M"> <x>0</x> <y>0</y> <z>0.00108437</z> </location>
    <pointmass name="battery">
      <weight unit="KG">0.181</weight>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.040</z> </location>
    </pointmass>
    <!-- Payload for per-episode mass changes and CoM shifts; Python sets weight and location. -->
    <pointmass name="payload">
      <weight unit="KG">0</weight>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.00966382</z> </location>
    </pointmass>
  </mass_balance>

  <!-- Four legs and four top bumpers, so the drone can stand, land, and rest upside down after a crash.
       Stiffness estimate: a 6 m/s crash onto a single contact stops within about 5 cm (10000 N/m each; standing
       on four legs sinks 0.2 mm); damping about half of critical for the four legs. -->
  <ground_reactions>
    <contact type="STRUCTURE" name="LEG_FRONT_LEFT">
      <location unit="M"> <x>-0.05</x> <y>-0.05</y> <z>-0.045</z> </location>
      <static_friction>0.8</static_friction> <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">10000</spring_coeff> <damping_coeff unit="N/M/SEC">45</damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEG_FRONT_RIGHT">
      <location unit="M"> <x>-0.05</x> <y>0.05</y> <z>-0.045</z> </location>
      <static_friction>0.8</static_friction> <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">10000</spring_coeff> <damping_coeff unit="N/M/SEC">45</damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEG_REAR_LEFT">
      <location unit="M"> <x>0.05</x> <y>-0.05</y> <z>-0.045</z> </location>
      <static_friction>0.8</static_friction> <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">10000</spring_coeff> <damping_coeff unit="N/M/SEC">45</damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEG_REAR_RIGHT">
      <location unit="M"> <x>0.05</x> <y>0.05</y> <z>-0.045</z> </location>
      <static_friction>0.8</static_friction> <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">10000</spring_coeff> <damping_coeff unit="N/M/SEC">45</damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="TOP_FRONT_LEFT">
      <location unit="M"> <x>-0.05</x> <y>-0.05</y> <z>0.06</z> </location>
      <static_friction>0.8</static_friction> <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">10000</spring_coeff> <damping_coeff unit="N/M/SEC">45</damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="TOP_FRONT_RIGHT">
      <location unit="M"> <x>-0.05</x> <y>0.05</y> <z>0.06</z> </location>
      <static_friction>0.8</static_friction> <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">10000</spring_coeff> <damping_coeff unit="N/M/SEC">45</damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="TOP_REAR_LEFT">
      <location unit="M"> <x>0.05</x> <y>-0.05</y> <z>0.06</z> </location>
      <static_friction>0.8</static_friction> <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">10000</spring_coeff> <damping_coeff unit="N/M/SEC">45</damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="TOP_REAR_RIGHT">
      <location unit="M"> <x>0.05</x> <y>0.05</y> <z>0.06</z> </location>
      <static_friction>0.8</static_friction> <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">10000</spring_coeff> <damping_coeff unit="N/M/SEC">45</damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion/>

  <!-- Inputs the harness writes, declared so that a run without them is well defined. -->
  <system name="inputs">
    <property value="0">fcs/motor-cmd-1</property>
    <property value="0">fcs/motor-cmd-2</property>
    <property value="0">fcs/motor-cmd-3</property>
    <property value="0">fcs/motor-cmd-4</property>
    <property value="0">disturbance/force-north-N</property>
    <property value="0">disturbance/force-east-N</property>
    <property value="0">disturbance/force-down-N</property>
    <!-- Set by harness/cage.py at load; a cage of zero size would crush the drone, so the Sim always sets them. -->
    <property value="0">cage/x-min-m</property>
    <property value="0">cage/x-max-m</property>
    <property value="0">cage/y-min-m</property>
    <property value="0">cage/y-max-m</property>
    <property value="0">cage/z-max-m</property>
  </system>

  <system name="battery">
    <!-- 4S 1400 mAh LiPo. Open-circuit voltage per cell against state of charge: a typical LiPo discharge
         curve (estimate). Internal resistance of pack and leads, rising as the pack empties (estimate). -->
    <property value="1.0">battery/soc-initial</property>
    <property value="1.4">battery/capacity-ah</property>
    <property value="4">battery/cells</property>
    <!-- Raspberry Pi 4, flight controller and 24 ToF sensors through the BEC, seen at pack voltage (estimate). -->
    <property value="0.35">battery/avionics-current-A</property>
    <!-- Multiplies the internal resistance: a weak cell sags more under load (a fault; 1 otherwise). -->
    <property value="1">battery/resistance-scale</property>
    <!-- State carried from frame to frame; declared so that a reset restores it. -->
    <property value="0">battery/charge-used-ah</property>
    <property value="0">battery/current-A</property>

    <channel name="battery">
      <!-- Accumulated by hand rather than with an <integrator>: a reset then restores it to its declared 0,
           and JSBSim's run_ic pass (dt = 0) adds nothing. -->
      <fcs_function name="battery/charge-used-ah">
        <function> <sum> <property>battery/charge-used-ah</property>
          <product> <property>battery/current-A</property> <property>simulation/dt</property>
            <value>0.000277777777778</value> </product> </sum> </function>
      </fcs_function>
      <fcs_function name="battery/soc">
        <function>
          <difference>
            <property>battery/soc-initial</property>
            <quotient> <property>battery/charge-used-ah</property> <property>battery/capacity-ah</property> </quotient>
          </difference>
        </function>
        <clipto> <min>0</min> <max>1</max> </clipto>
      </fcs_function>
      <fcs_function name="battery/open-circuit-V">
        <function>
          <product>
            <property>battery/cells</property>
            <table>
              <independentVar lookup="row">battery/soc</independentVar>
              <tableData>
                0.00  3.27
                0.05  3.50
                0.10  3.61
                0.20  3.70
                0.30  3.75
                0.40  3.79
                0.50  3.83
                0.60  3.87
                0.70  3.92
                0.80  4.00
                0.90  4.08
                1.00  4.20
              </tableData>
            </table>
          </product>
        </function>
      </fcs_function>
      <fcs_function name="battery/resistance-ohm">
        <function>
          <product> <property>battery/resistance-scale</property>
          <table>
            <independentVar lookup="row">battery/soc</independentVar>
            <tableData>
              0.00  0.070
              0.20  0.050
              1.00  0.040
            </tableData>
          </table>
          </product>
        </function>
      </fcs_function>
      <!-- Terminal voltage from the previous frame's current: the motor lag keeps this loop stable. -->
      <fcs_function name="battery/voltage-V">
        <function>
          <difference>
            <property>battery/open-circuit-V</property>
            <product> <property>battery/current-A</property> <property>battery/resistance-ohm</property> </product>
          </difference>
        </function>
        <clipto> <min>1</min> <max>100</max> </clipto>
      </fcs_function>
    </channel>
  </system>

  <system name="motors">
    <!-- Thrust T = kT w^2 and reaction torque Q = kQ w^2 (estimates: kT 5.6e-7 N/(rad/s)^2, Q/T = 0.0098 m).
         Loaded speed per volt kv-eff (estimate: 86 % of the 2600 kv nameplate) caps the rotor speed, so the
         hover command rises as the battery sags; 5.9 N of maximum thrust per motor on a full battery.
         First-order motor lag, time constant 30 ms (estimate; 20 to 40 ms is typical). Electrical power
         is Q w / efficiency (estimate 0.75 for motor and ESC). -->
    <property value="5.6e-7">motor/kT</property>
    <property value="5.5e-9">motor/kQ</property>
    <property value="233.0">motor/kv-eff-rad_s_per_V</property>
    <property value="33.333">motor/lag-c1</property>
    <property value="0.75">motor/efficiency</property>
    <!-- Fraction of its thrust each rotor still gives (a damaged prop): 1 unless a fault says otherwise. -->
    <property value="1">motor/health-1</property>
    <property value="1">motor/health-2</property>
    <property value="1">motor/health-3</property>
    <property value="1">motor/health-4</property>
    <property value="0">motor/speed-rad_s-1</property>
    <property value="0">motor/speed-rad_s-2</property>
    <property value="0">motor/speed-rad_s-3</property>
    <property value="0">motor/speed-rad_s-4</property>

    <!-- Command to steady-state speed, as a fraction of the voltage-limited maximum. Shaped like the
         nearby thrust-stand data (1605-3900kv, 4-inch, 16 V: 91/335/637/863 g at 25/50/75/100 %):
         speed fraction = sqrt(thrust fraction), so thrust is roughly linear in the command from 25 % up. -->
    <channel name="motor speeds">
      <fcs_function name="motor/speed-fraction-1">
        <function> <table> <independentVar lookup="row">fcs/motor-cmd-1</independentVar>
          <tableData>
            0.00 0.0000
            0.25 0.3247
            0.50 0.6230
            0.75 0.8591
            1.00 1.0000
          </tableData> </table> </function>
      </fcs_function>
      <fcs_function name="motor/speed-fraction-2">
        <function> <table> <independentVar lookup="row">fcs/motor-cmd-2</independentVar>
          <tableData>
            0.00 0.0000
            0.25 0.3247
            0.50 0.6230
            0.75 0.8591
            1.00 1.0000
          </tableData> </table> </function>
      </fcs_function>
      <fcs_function name="motor/speed-fraction-3">
        <function> <table> <independentVar lookup="row">fcs/motor-cmd-3</independentVar>
          <tableData>
            0.00 0.0000
            0.25 0.3247
            0.50 0.6230
            0.75 0.8591
            1.00 1.0000
          </tableData> </table> </function>
      </fcs_function>
      <fcs_function name="motor/speed-fraction-4">
        <function> <table> <independentVar lookup="row">fcs/motor-cmd-4</independentVar>
          <tableData>
            0.00 0.0000
            0.25 0.3247
            0.50 0.6230
            0.75 0.8591
            1.00 1.0000
          </tableData> </table> </function>
      </fcs_function>
      <fcs_function name="motor/max-speed-rad_s">
        <function> <product> <property>motor/kv-eff-rad_s_per_V</property> <property>battery/voltage-V</property> </product> </function>
      </fcs_function>
    </channel>

    <channel name="motor lag">
      <fcs_function name="motor/target-1">
        <function> <product> <property>motor/speed-fraction-1</property> <property>motor/max-speed-rad_s</property> </product> </function>
      </fcs_function>
      <fcs_function name="motor/target-2">
        <function> <product> <property>motor/speed-fraction-2</property> <property>motor/max-speed-rad_s</property> </product> </function>
      </fcs_function>
      <fcs_function name="motor/target-3">
        <function> <product> <property>motor/speed-fraction-3</property> <property>motor/max-speed-rad_s</property> </product> </function>
      </fcs_function>
      <fcs_function name="motor/target-4">
        <function> <product> <property>motor/speed-fraction-4</property> <property>motor/max-speed-rad_s</property> </product> </function>
      </fcs_function>
      <!-- The lag is stepped by hand, exactly (1 - exp(-dt/tau)) per frame, rather than with a JSBSim
           lag_filter: a reset then keeps rotor speeds that the harness writes, so a flight can start in hover. -->
      <fcs_function name="motor/lag-gain">
        <function> <difference> <value>1</value> <exp> <product> <value>-1</value>
          <property>simulation/dt</property> <property>motor/lag-c1</property> </product> </exp> </difference> </function>
      </fcs_function>
      <fcs_function name="motor/speed-rad_s-1">
        <function> <sum> <property>motor/speed-rad_s-1</property> <product> <property>motor/lag-gain</property>
          <difference> <property>motor/target-1</property> <property>motor/speed-rad_s-1</property> </difference>
        </product> </sum> </function>
      </fcs_function>
      <fcs_function name="motor/speed-rad_s-2">
        <function> <sum> <property>motor/speed-rad_s-2</property> <product> <property>motor/lag-gain</property>
          <difference> <property>motor/target-2</property> <property>motor/speed-rad_s-2</property> </difference>
        </product> </sum> </function>
      </fcs_function>
      <fcs_function name="motor/speed-rad_s-3">
        <function> <sum> <property>motor/speed-rad_s-3</property> <product> <property>motor/lag-gain</property>
          <difference> <property>motor/target-3</property> <property>motor/speed-rad_s-3</property> </difference>
        </product> </sum> </function>
      </fcs_function>
      <fcs_function name="motor/speed-rad_s-4">
        <function> <sum> <property>motor/speed-rad_s-4</property> <product> <property>motor/lag-gain</property>
          <difference> <property>motor/target-4</property> <property>motor/speed-rad_s-4</property> </difference>
        </product> </sum> </function>
      </fcs_function>
    </channel>

    <channel name="rotor forces">
      <fcs_function name="motor/thrust-lbf-1">
        <function> <product> <value>0.224809</value> <property>motor/kT</property>
          <pow> <property>motor/speed-rad_s-1</property> <value>2</value> </pow>
          <property>motor/health-1</property> </product> </function>
      </fcs_function>
      <fcs_function name="motor/thrust-lbf-2">
        <function> <product> <value>0.224809</value> <property>motor/kT</property>
          <pow> <property>motor/speed-rad_s-2</property> <value>2</value> </pow>
          <property>motor/health-2</property> </product> </function>
      </fcs_function>
      <fcs_function name="motor/thrust-lbf-3">
        <function> <product> <value>0.224809</value> <property>motor/kT</property>
          <pow> <property>motor/speed-rad_s-3</property> <value>2</value> </pow>
          <property>motor/health-3</property> </product> </function>
      </fcs_function>
      <fcs_function name="motor/thrust-lbf-4">
        <function> <product> <value>0.224809</value> <property>motor/kT</property>
          <pow> <property>motor/speed-rad_s-4</property> <value>2</value> </pow>
          <property>motor/health-4</property> </product> </function>
      </fcs_function>
      <!-- M1 (rear right) and M4 (front left) spin clockwise seen from above (props in), so their reaction
           torque turns the body counter-clockwise: nose left, negative body n. M2 and M3 the opposite. -->
      <fcs_function name="motor/yaw-moment-lbsft">
        <function> <product> <value>0.737562</value> <property>motor/kQ</property>
          <difference>
            <sum>
              <pow> <property>motor/speed-rad_s-2</property> <value>2</value> </pow>
              <pow> <property>motor/speed-rad_s-3</property> <value>2</value> </pow>
            </sum>
            <sum>
              <pow> <property>motor/speed-rad_s-1</property> <value>2</value> </pow>
              <pow> <property>motor/speed-rad_s-4</property> <value>2</value> </pow>
            </sum>
          </difference>
        </product> </function>
      </fcs_function>
      <!-- Total current: motors' electrical power over the terminal voltage, plus the avionics. -->
      <fcs_function name="battery/current-A">
        <function> <sum>
          <property>battery/avionics-current-A</property>
          <quotient>
            <product> <property>motor/kQ</property>
              <sum>
                <pow> <property>motor/speed-rad_s-1</property> <value>3</value> </pow>
                <pow> <property>motor/speed-rad_s-2</property> <value>3</value> </pow>
                <pow> <property>motor/speed-rad_s-3</property> <value>3</value> </pow>
                <pow> <property>motor/speed-rad_s-4</property> <value>3</value> </pow>
              </sum>
            </product>
            <product> <property>motor/efficiency</property> <property>battery/voltage-V</property> </product>
          </quotient>
        </sum> </function>
      </fcs_function>
    </channel>
  </system>

  <!-- The cage frame (harness/cage.py): x east, y north, z up, origin on the floor at the cage's centre,
       which JSBSim places at lat 0, lon 0, sea level on the planet above. -->
  <system name="cage">
    <channel name="cage state">
      <fcs_function name="cage/x-m">
        <function> <product> <property>position/long-gc-rad</property>
          <property>inertial/sea-level-radius_ft</property> <value>0.3048</value> </product> </function>
      </fcs_function>
      <fcs_function name="cage/y-m">
        <function> <product> <property>position/lat-gc-rad</property>
          <property>inertial/sea-level-radius_ft</property> <value>0.3048</value> </product> </function>
      </fcs_function>
      <fcs_function name="cage/z-m">
        <function> <product> <property>position/h-sl-ft</property> <value>0.3048</value> </product> </function>
      </fcs_function>
      <fcs_function name="cage/vx-mps">
        <function> <product> <property>velocities/v-east-fps</property> <value>0.3048</value> </product> </function>
      </fcs_function>
      <fcs_function name="cage/vy-mps">
        <function> <product> <property>velocities/v-north-fps</property> <value>0.3048</value> </product> </function>
      </fcs_function>
      <fcs_function name="cage/vz-mps">
        <function> <product> <property>velocities/v-down-fps</property> <value>-0.3048</value> </product> </function>
      </fcs_function>
    </channel>

    <!-- Walls and ceiling push back on the frame's bumper (a sphere of bumper-radius around the CG,
         top-height above it for the ceiling): a spring and a damper that only push (estimates: the same
         stiffness as the legs, so a 6 m/s hit stops within a few cm). The floor is JSBSim's ground. -->
    <property value="0.14">cage/bumper-radius-m</property>
    <property value="0.07">cage/bumper-top-m</property>
    <property value="12000">cage/contact-stiffness-N_m</property>
    <property value="60">cage/contact-damping-N_s_m</property>
    <channel name="cage contact">
      <fcs_function name="cage/pen-east-m">
        <function> <difference> <sum> <property>cage/x-m</property> <property>cage/bumper-radius-m</property> </sum>
          <property>cage/x-max-m</property> </difference> </function>
      </fcs_function>
      <fcs_function name="cage/pen-west-m">
        <function> <difference> <property>cage/x-min-m</property>
          <difference> <property>cage/x-m</property> <property>cage/bumper-radius-m</property> </difference> </difference> </function>
      </fcs_function>
      <fcs_function name="cage/pen-north-m">
        <function> <difference> <sum> <property>cage/y-m</property> <property>cage/bumper-radius-m</property> </sum>
          <property>cage/y-max-m</property> </difference> </function>
      </fcs_function>
      <fcs_function name="cage/pen-south-m">
        <function> <difference> <property>cage/y-min-m</property>
          <difference> <property>cage/y-m</property> <property>cage/bumper-radius-m</property> </difference> </difference> </function>
      </fcs_function>
      <fcs_function name="cage/pen-ceiling-m">
        <function> <difference> <sum> <property>cage/z-m</property> <property>cage/bumper-top-m</property> </sum>
          <property>cage/z-max-m</property> </difference> </function>
      </fcs_function>
      <!-- Each force is in lbf, pointing back into the cage; the velocity term is the speed into the wall. -->
      <fcs_function name="cage/force-east-lbf">
        <function> <ifthen> <gt> <property>cage/pen-east-m</property> <value>0</value> </gt>
          <product> <value>0.224809</value> <max> <value>0</value> <sum>
            <product> <property>cage/contact-stiffness-N_m</property> <property>cage/pen-east-m</property> </product>
            <product> <property>cage/contact-damping-N_s_m</property> <property>cage/vx-mps</property> </product>
          </sum> </max> </product> <value>0</value> </ifthen> </function>
      </fcs_function>
      <fcs_function name="cage/force-west-lbf">
        <function> <ifthen> <gt> <property>cage/pen-west-m</property> <value>0</value> </gt>
          <product> <value>0.224809</value> <max> <value>0</value> <difference>
            <product> <property>cage/contact-stiffness-N_m</property> <property>cage/pen-west-m</property> </product>
            <product> <property>cage/contact-damping-N_s_m</property> <property>cage/vx-mps</property> </product>
          </difference> </max> </product> <value>0</value> </ifthen> </function>
      </fcs_function>
      <fcs_function name="cage/force-north-lbf">
        <function> <ifthen> <gt> <property>cage/pen-north-m</property> <value>0</value> </gt>
          <product> <value>0.224809</value> <max> <value>0</value> <sum>
            <product> <property>cage/contact-stiffness-N_m</property> <property>cage/pen-north-m</property> </product>
            <product> <property>cage/contact-damping-N_s_m</property> <property>cage/vy-mps</property> </product>
          </sum> </max> </product> <value>0</value> </ifthen> </function>
      </fcs_function>
      <fcs_function name="cage/force-south-lbf">
        <function> <ifthen> <gt> <property>cage/pen-south-m</property> <value>0</value> </gt>
          <product> <value>0.224809</value> <max> <value>0</value> <difference>
            <product> <property>cage/contact-stiffness-N_m</property> <property>cage/pen-south-m</property> </product>
            <product> <property>cage/contact-damping-N_s_m</property> <property>cage/vy-mps</property> </product>
          </difference> </max> </product> <value>0</value> </ifthen> </function>
      </fcs_function>
      <fcs_function name="cage/force-ceiling-lbf">
        <function> <ifthen> <gt> <property>cage/pen-ceiling-m</property> <value>0</value> </gt>
          <product> <value>0.224809</value> <max> <value>0</value> <sum>
            <product> <property>cage/contact-stiffness-N_m</property> <property>cage/pen-ceiling-m</property> </product>
            <product> <property>cage/contact-damping-N_s_m</property> <property>cage/vz-mps</property> </product>
          </sum> </max> </product> <value>0</value> </ifthen> </function>
      </fcs_function>
    </channel>
  </system>

  <!-- Body drag: rotor drag, linear in air speed, plus form drag, quadratic (estimates: 0.25 / 0.15 N s/m
       linear, CdA 0.010 / 0.030 m^2 horizontally / vertically). The cage air is still, so drag uses the
       ground-relative body velocity: JSBSim's initial-condition code leaves ~1e-16 fps of "wind" that
       depends on the previous episode, which would otherwise break bit-identical resets. -->
  <system name="drag">
    <property value="0.25">drag/linear-xy-N_s_m</property>
    <property value="0.15">drag/linear-z-N_s_m</property>
    <property value="0.010">drag/cda-xy-m2</property>
    <property value="0.030">drag/cda-z-m2</property>
    <channel name="drag">
      <fcs_function name="drag/x-lbf">
        <function> <product> <value>-0.224809</value> <property>velocities/u-fps</property> <value>0.3048</value>
          <sum> <property>drag/linear-xy-N_s_m</property>
            <product> <value>0.5</value> <property>atmosphere/rho-slugs_ft3</property> <value>515.379</value>
              <property>drag/cda-xy-m2</property> <abs> <property>velocities/u-fps</property> </abs> <value>0.3048</value>
            </product> </sum> </product> </function>
      </fcs_function>
      <fcs_function name="drag/y-lbf">
        <function> <product> <value>-0.224809</value> <property>velocities/v-fps</property> <value>0.3048</value>
          <sum> <property>drag/linear-xy-N_s_m</property>
            <product> <value>0.5</value> <property>atmosphere/rho-slugs_ft3</property> <value>515.379</value>
              <property>drag/cda-xy-m2</property> <abs> <property>velocities/v-fps</property> </abs> <value>0.3048</value>
            </product> </sum> </product> </function>
      </fcs_function>
      <fcs_function name="drag/z-lbf">
        <function> <product> <value>-0.224809</value> <property>velocities/w-fps</property> <value>0.3048</value>
          <sum> <property>drag/linear-z-N_s_m</property>
            <product> <value>0.5</value> <property>atmosphere/rho-slugs_ft3</property> <value>515.379</value>
              <property>drag/cda-z-m2</property> <abs> <property>velocities/w-fps</property> </abs> <value>0.3048</value>
            </product> </sum> </product> </function>
      </fcs_function>
    </channel>
  </system>

  <!-- Drag is an external force above; JSBSim still wants its body axes declared. -->
  <aerodynamics>
    <axis name="X"/>
    <axis name="Y"/>
    <axis name="Z"/>
    <axis name="ROLL"/>
    <axis name="PITCH"/>
    <axis name="YAW"/>
  </aerodynamics>

  <external_reactions>
    <!-- Rotor thrust along body -z at each motor. Betaflight QUAD X: M1 rear right, M2 front right,
         M3 rear left, M4 front left; arms 0.062 m in x and y (0.175 m motor-to-motor diagonal). -->
    <force name="rotor-1" frame="BODY">
      <function> <property>motor/thrust-lbf-1</property> </function>
      <location unit="M"> <x>0.062</x> <y>0.062</y> <z>0.015</z> </location>
      <direction> <x>0</x> <y>0</y> <z>-1</z> </direction>
    </force>
    <force name="rotor-2" frame="BODY">
      <function> <property>motor/thrust-lbf-2</property> </function>
      <location unit="M"> <x>-0.062</x> <y>0.062</y> <z>0.015</z> </location>
      <direction> <x>0</x> <y>0</y> <z>-1</z> </direction>
    </force>
    <force name="rotor-3" frame="BODY">
      <function> <property>motor/thrust-lbf-3</property> </function>
      <location unit="M"> <x>0.062</x> <y>-0.062</y> <z>0.015</z> </location>
      <direction> <x>0</x> <y>0</y> <z>-1</z> </direction>
    </force>
    <force name="rotor-4" frame="BODY">
      <function> <property>motor/thrust-lbf-4</property> </function>
      <location unit="M"> <x>-0.062</x> <y>-0.062</y> <z>0.015</z> </location>
      <direction> <x>0</x> <y>0</y> <z>-1</z> </direction>
    </force>
    <moment name="rotor-reaction" frame="BODY">
      <function> <property>motor/yaw-moment-lbsft</property> </function>
      <direction> <x>0</x> <y>0</y> <z>1</z> </direction>
    </moment>

    <force name="drag-x" frame="BODY">
      <function> <property>drag/x-lbf</property> </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.00966382</z> </location>
      <direction> <x>1</x> <y>0</y> <z>0</z> </direction>
    </force>
    <force name="drag-y" frame="BODY">
      <function> <property>drag/y-lbf</property> </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.00966382</z> </location>
      <direction> <x>0</x> <y>1</y> <z>0</z> </direction>
    </force>
    <force name="drag-z" frame="BODY">
      <function> <property>drag/z-lbf</property> </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.00966382</z> </location>
      <direction> <x>0</x> <y>0</y> <z>1</z> </direction>
    </force>

    <!-- Cage walls and ceiling, in the local frame (north, east, down), acting at the CG. -->
    <force name="wall-east" frame="LOCAL">
      <function> <property>cage/force-east-lbf</property> </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.00966382</z> </location>
      <direction> <x>0</x> <y>-1</y> <z>0</z> </direction>
    </force>
    <force name="wall-west" frame="LOCAL">
      <function> <property>cage/force-west-lbf</property> </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.00966382</z> </location>
      <direction> <x>0</x> <y>1</y> <z>0</z> </direction>
    </force>
    <force name="wall-north" frame="LOCAL">
      <function> <property>cage/force-north-lbf</property> </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.00966382</z> </location>
      <direction> <x>-1</x> <y>0</y> <z>0</z> </direction>
    </force>
    <force name="wall-south" frame="LOCAL">
      <function> <property>cage/force-south-lbf</property> </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.00966382</z> </location>
      <direction> <x>1</x> <y>0</y> <z>0</z> </direction>
    </force>
    <force name="ceiling" frame="LOCAL">
      <function> <property>cage/force-ceiling-lbf</property> </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.00966382</z> </location>
      <direction> <x>0</x> <y>0</y> <z>1</z> </direction>
    </force>

    <!-- External disturbance (wind or gust force) from the harness, in the local frame, newtons. -->
    <force name="disturbance-north" frame="LOCAL">
      <function> <product> <value>0.224809</value> <property>disturbance/force-north-N</property> </product> </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.00966382</z> </location>
      <direction> <x>1</x> <y>0</y> <z>0</z> </direction>
    </force>
    <force name="disturbance-east" frame="LOCAL">
      <function> <product> <value>0.224809</value> <property>disturbance/force-east-N</property> </product> </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.00966382</z> </location>
      <direction> <x>0</x> <y>1</y> <z>0</z> </direction>
    </force>
    <force name="disturbance-down" frame="LOCAL">
      <function> <product> <value>0.224809</value> <property>disturbance/force-down-N</property> </product> </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0.00966382</z> </location>
      <direction> <x>0</x> <y>0</y> <z>1</z> </direction>
    </force>
  </external_reactions>

</fdm_config>
