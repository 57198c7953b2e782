<?xml version='1.0' encoding='UTF-8'?>
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab containers="1" tab_name="Position">
   <Container>
    <DockSplitter count="3" orientation="-" sizes="0.333333;0.333333;0.333333">
     <DockArea name="N (m)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/truth/position[0]"/>
       <curve color="#d62728" name="/measurement/position[0]"/>
       <curve color="#2ca02c" name="/reference/position[0]"/>
      </plot>
     </DockArea>
     <DockArea name="E (m)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/truth/position[1]"/>
       <curve color="#d62728" name="/measurement/position[1]"/>
       <curve color="#2ca02c" name="/reference/position[1]"/>
      </plot>
     </DockArea>
     <DockArea name="D (m)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/truth/position[2]"/>
       <curve color="#d62728" name="/measurement/position[2]"/>
       <curve color="#2ca02c" name="/reference/position[2]"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab containers="1" tab_name="Attitude">
   <Container>
    <DockSplitter count="3" orientation="-" sizes="0.333333;0.333333;0.333333">
     <DockArea name="roll (rad)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/truth/euler[0]"/>
       <curve color="#d62728" name="/measurement/euler[0]"/>
       <curve color="#2ca02c" name="/reference/euler[0]"/>
      </plot>
     </DockArea>
     <DockArea name="pitch (rad)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/truth/euler[1]"/>
       <curve color="#d62728" name="/measurement/euler[1]"/>
       <curve color="#2ca02c" name="/reference/euler[1]"/>
      </plot>
     </DockArea>
     <DockArea name="yaw (rad)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/truth/euler[2]"/>
       <curve color="#d62728" name="/measurement/euler[2]"/>
       <curve color="#2ca02c" name="/reference/euler[2]"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab containers="1" tab_name="Disturbances">
   <Container>
    <DockSplitter count="6" orientation="-" sizes="0.166667;0.166667;0.166667;0.166667;0.166667;0.166667">
     <DockArea name="sigma_rho N (m/s^2)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/estimate/translation/sigma_rho[0]"/>
       <curve color="#d62728" name="/truth/disturbance_translation[0]"/>
      </plot>
     </DockArea>
     <DockArea name="sigma_rho E (m/s^2)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/estimate/translation/sigma_rho[1]"/>
       <curve color="#d62728" name="/truth/disturbance_translation[1]"/>
      </plot>
     </DockArea>
     <DockArea name="sigma_rho D (m/s^2)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/estimate/translation/sigma_rho[2]"/>
       <curve color="#d62728" name="/truth/disturbance_translation[2]"/>
      </plot>
     </DockArea>
     <DockArea name="varsigma_xi roll (rad/s^2)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/estimate/rotation/varsigma_xi[0]"/>
       <curve color="#d62728" name="/truth/disturbance_rotation[0]"/>
      </plot>
     </DockArea>
     <DockArea name="varsigma_xi pitch (rad/s^2)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/estimate/rotation/varsigma_xi[1]"/>
       <curve color="#d62728" name="/truth/disturbance_rotation[1]"/>
      </plot>
     </DockArea>
     <DockArea name="varsigma_xi yaw (rad/s^2)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/estimate/rotation/varsigma_xi[2]"/>
       <curve color="#d62728" name="/truth/disturbance_rotation[2]"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab containers="1" tab_name="Rotors">
   <Container>
    <DockSplitter count="3" orientation="-" sizes="0.333333;0.333333;0.333333">
     <DockArea name="modelled rotor speeds (rad/s)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/rotor_speed/model/rad_s[0]"/>
       <curve color="#d62728" name="/rotor_speed/model/rad_s[1]"/>
       <curve color="#2ca02c" name="/rotor_speed/model/rad_s[2]"/>
       <curve color="#ff7f0e" name="/rotor_speed/model/rad_s[3]"/>
       <curve color="#9467bd" name="/rotor_speed/model/rad_s[4]"/>
       <curve color="#8c564b" name="/rotor_speed/model/rad_s[5]"/>
      </plot>
     </DockArea>
     <DockArea name="true rotor speeds (rad/s, simulation)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/truth/rotor_speeds[0]"/>
       <curve color="#d62728" name="/truth/rotor_speeds[1]"/>
       <curve color="#2ca02c" name="/truth/rotor_speeds[2]"/>
       <curve color="#ff7f0e" name="/truth/rotor_speeds[3]"/>
       <curve color="#9467bd" name="/truth/rotor_speeds[4]"/>
       <curve color="#8c564b" name="/truth/rotor_speeds[5]"/>
      </plot>
     </DockArea>
     <DockArea name="PWM (us)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/command/pwm_us[0]"/>
       <curve color="#d62728" name="/command/pwm_us[1]"/>
       <curve color="#2ca02c" name="/command/pwm_us[2]"/>
       <curve color="#ff7f0e" name="/command/pwm_us[3]"/>
       <curve color="#9467bd" name="/command/pwm_us[4]"/>
       <curve color="#8c564b" name="/command/pwm_us[5]"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab containers="1" tab_name="Detector">
   <Container>
    <DockSplitter count="3" orientation="-" sizes="0.333333;0.333333;0.333333">
     <DockArea name="Vdot and threshold">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/detector/vdot"/>
       <curve color="#d62728" name="/detector/threshold"/>
      </plot>
     </DockArea>
     <DockArea name="per-model |varsigma_xi| (rad/s^2)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/detector/sigma_norms[0]"/>
       <curve color="#d62728" name="/detector/sigma_norms[1]"/>
       <curve color="#2ca02c" name="/detector/sigma_norms[2]"/>
       <curve color="#ff7f0e" name="/detector/sigma_norms[3]"/>
       <curve color="#9467bd" name="/detector/sigma_norms[4]"/>
       <curve color="#8c564b" name="/detector/sigma_norms[5]"/>
       <curve color="#e377c2" name="/detector/sigma_norms[6]"/>
      </plot>
     </DockArea>
     <DockArea name="mode">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/detector/mode"/>
       <curve color="#d62728" name="/detector/isolated_rotor"/>
       <curve color="#2ca02c" name="/command/mode"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab containers="1" tab_name="Timing and link">
   <Container>
    <DockSplitter count="3" orientation="-" sizes="0.333333;0.333333;0.333333">
     <DockArea name="tick period, latency, compute (s)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/timing/period_s"/>
       <curve color="#d62728" name="/timing/latency_s"/>
       <curve color="#2ca02c" name="/timing/compute_s"/>
      </plot>
     </DockArea>
     <DockArea name="link errors (cumulative)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/link/rx_errors"/>
       <curve color="#d62728" name="/link/rx_dropped"/>
       <curve color="#2ca02c" name="/link/mocap_rejected"/>
       <curve color="#ff7f0e" name="/link/watchdog_events"/>
      </plot>
     </DockArea>
     <DockArea name="bridge: last command age (ms)">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/bridge_status/last_command_age_ms"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <!-- - - - - - - - - - - - - - - -->
 <Plugins/>
 <customMathEquations/>
 <snippets/>
</root>
