# Inner-loop data for JSBSim's stock c172r, written by `fwformation tune c172r`
# (fwformation/backends/jsbsim/tune.py): identified on the open-loop model, gains by loop shaping,
# limits from the trim data; nothing here is tuned by hand. SI units, angles in rad.
# identified: trims 30-67.5 m/s, mass 1105.0 kg, design speed 42.5 m/s;
#   thrust 4784.5 N per unit throttle, lag (63 %) 1.53 s; roll mode 0.20 s, 0.88 rad/s per aileron;
#   short period 5.25 rad/s, damping 0.57, -1.73 g per elevator; yaw -0.24 rad/s and 0.12 rad per rudder
#   drag due to sideslip (rudder 0.1, 0.2, 0.3, 0.5): +63 N at 0.021 rad, +127 N at 0.042 rad, +193 N at 0.062 rad, +329 N at 0.104 rad
# check flight (3 aircraft, level turn, 30 s): worst follower 0.065 m RMS over the second half
model: c172r
stock: true
engine_start: true
engine_start_after_ic: false
prespin_propeller: false
mass_kg: 1104.95
surfaces:
  elevator: {command_property: fcs/elevator-cmd-norm, trim_property: fcs/pitch-trim-cmd-norm}
  aileron: {command_property: fcs/aileron-cmd-norm, trim_property: fcs/roll-trim-cmd-norm}
  rudder: {command_property: fcs/rudder-cmd-norm, trim_property: fcs/yaw-trim-cmd-norm}
throttle:
  command_property: fcs/throttle-cmd-norm
  range: [0.0, 1.0]
limits:
  max_bank_rad: 0.5236
  max_load_factor: 2.0
  alpha_max_rad: 0.2207
  alpha_stall_rad: 0.2807
  alpha_min_rad: -0.1
  min_airspeed_mps: 30.0
  airspeed_envelope_mps: [36.0, 54.5]
  overspeed_mps: 62.7
  max_climb_rate_mps: 4.33
  climb_rate_table:
  - [36.0, 3.688]
  - [42.17, 4.323]
  - [48.33, 4.409]
  - [54.5, 3.843]
  max_descent_rate_mps: 4.04
  descent_rate_table:
  - [36.0, 3.698]
  - [42.17, 4.016]
  - [48.33, 4.747]
  - [54.5, 5.897]
autopilot: {bank_kp: 2.0, p_max: 0.438, p_kp: 1.142, p_ki: 5.708, n_kp: 0.2897, n_ki: 1.52, q_kd: 0.3764, beta_kp: 2.549,
  r_kd: 1.248, acc_ki: 0.2, acc_i_max: 2.0, thr_kp: 0.2415, thr_ki: 0.01811, thr_climb_ff: 2.265, thr_kd: 0.2309, rate_p_kp: 1.142,
  rate_p_ki: 5.708, rate_q_kp: 1.255, rate_q_ki: 6.585, rate_r_kp: 1.248, rate_r_ki: 0.6241}
energy: {schedule_airspeed_mps: 42.48, airspeed_margin_mps: 1.0, te_ff: 2.265, v_bw: 0.5229, te_kp: 2.265, te_ki: 0.3397,
  acc_ki: 0.6, alpha_kp: 7.984, slip_max: 0.1036, slip_span: 0.06879}
trims:
- {airspeed_mps: 30.0, alpha_rad: 0.2186, pitch_trim_norm: -0.4085, throttle: 0.7862}
- {airspeed_mps: 32.5, alpha_rad: 0.1603, pitch_trim_norm: -0.2297, throttle: 0.7505}
- {airspeed_mps: 35.0, alpha_rad: 0.121, pitch_trim_norm: -0.1177, throttle: 0.7185}
- {airspeed_mps: 37.5, alpha_rad: 0.097, pitch_trim_norm: -0.0532, throttle: 0.7041}
- {airspeed_mps: 40.0, alpha_rad: 0.0843, pitch_trim_norm: -0.0195, throttle: 0.7139}
- {airspeed_mps: 42.5, alpha_rad: 0.0682, pitch_trim_norm: 0.0292, throttle: 0.7174}
- {airspeed_mps: 45.0, alpha_rad: 0.0547, pitch_trim_norm: 0.0744, throttle: 0.729}
- {airspeed_mps: 47.5, alpha_rad: 0.0431, pitch_trim_norm: 0.1127, throttle: 0.7446}
- {airspeed_mps: 50.0, alpha_rad: 0.0333, pitch_trim_norm: 0.1451, throttle: 0.7616}
- {airspeed_mps: 52.5, alpha_rad: 0.0248, pitch_trim_norm: 0.173, throttle: 0.7817}
- {airspeed_mps: 55.0, alpha_rad: 0.0175, pitch_trim_norm: 0.1968, throttle: 0.8017}
- {airspeed_mps: 57.5, alpha_rad: 0.0111, pitch_trim_norm: 0.218, throttle: 0.8255}
- {airspeed_mps: 60.0, alpha_rad: 0.0054, pitch_trim_norm: 0.2363, throttle: 0.8497}
- {airspeed_mps: 62.5, alpha_rad: 0.0005, pitch_trim_norm: 0.2522, throttle: 0.8751}
- {airspeed_mps: 65.0, alpha_rad: -0.004, pitch_trim_norm: 0.2669, throttle: 0.9062}
- {airspeed_mps: 67.5, alpha_rad: -0.0081, pitch_trim_norm: 0.28, throttle: 0.9473}
