# Inner-loop data for JSBSim's stock t6texan2, written by `fwformation tune t6texan2`
# (fwformation/backends/jsbsim/tune.py): identified on the open-loop model, gains by loop shaping,
# limits from the trim data; nothing here is tuned by hand. SI units, angles in rad.
# identified: trims 47.5-115 m/s, mass 2721.6 kg, design speed 71.2 m/s;
#   thrust 12410.6 N per unit throttle, lag (63 %) 0.09 s; roll mode 0.32 s, 1.93 rad/s per aileron;
#   short period 3.92 rad/s, damping 0.38, -2.80 g per elevator; yaw -0.55 rad/s and 0.20 rad per rudder
#   drag due to sideslip (rudder 0.1, 0.2, 0.3, 0.5): +517 N at 0.045 rad, +1061 N at 0.090 rad, +1632 N at 0.134 rad, +2869 N at 0.223 rad
# check flight (3 aircraft, level turn, 30 s): worst follower 0.045 m RMS over the second half
model: t6texan2
stock: true
engine_start: true
engine_start_after_ic: false
prespin_propeller: false
mass_kg: 2721.55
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
  alpha_max_rad: 0.2208
  alpha_stall_rad: 0.2808
  alpha_min_rad: -0.1
  min_airspeed_mps: 47.5
  airspeed_envelope_mps: [57.0, 97.5]
  overspeed_mps: 112.1
  max_climb_rate_mps: 15.59
  climb_rate_table:
  - [57.0, 13.698]
  - [70.5, 15.621]
  - [84.0, 15.064]
  - [97.5, 11.302]
  max_descent_rate_mps: 9.36
  descent_rate_table:
  - [57.0, 6.81]
  - [70.5, 9.216]
  - [84.0, 13.002]
  - [97.5, 19.462]
autopilot: {bank_kp: 1.5, p_max: 0.9633, p_kp: 0.519, p_ki: 1.622, n_kp: 0.1787, n_ki: 0.7011, q_kd: 0.3891, beta_kp: 1.491,
  r_kd: 0.5441, acc_ki: 0.2, acc_i_max: 2.0, thr_kp: 0.6579, thr_ki: 0.04934, thr_climb_ff: 2.151, thr_kd: 0.2193, rate_p_kp: 0.519,
  rate_p_ki: 1.622, rate_q_kp: 1.297, rate_q_ki: 5.089, rate_r_kp: 0.5441, rate_r_ki: 0.272}
energy: {schedule_airspeed_mps: 71.17, airspeed_margin_mps: 1.0, te_ff: 2.151, v_bw: 1.5, te_kp: 2.151, te_ki: 0.3226, acc_ki: 0.6,
  alpha_kp: 9.532, slip_max: 0.2232, slip_span: 0.2312}
trims:
- {airspeed_mps: 47.5, alpha_rad: 0.203, pitch_trim_norm: -0.5712, throttle: 0.6254}
- {airspeed_mps: 50.0, alpha_rad: 0.1662, pitch_trim_norm: -0.4544, throttle: 0.6076}
- {airspeed_mps: 52.5, alpha_rad: 0.1376, pitch_trim_norm: -0.3638, throttle: 0.5966}
- {airspeed_mps: 55.0, alpha_rad: 0.1198, pitch_trim_norm: -0.3074, throttle: 0.5862}
- {airspeed_mps: 57.5, alpha_rad: 0.1023, pitch_trim_norm: -0.2524, throttle: 0.5743}
- {airspeed_mps: 60.0, alpha_rad: 0.0942, pitch_trim_norm: -0.2269, throttle: 0.5839}
- {airspeed_mps: 62.5, alpha_rad: 0.0865, pitch_trim_norm: -0.2027, throttle: 0.5927}
- {airspeed_mps: 65.0, alpha_rad: 0.0763, pitch_trim_norm: -0.1708, throttle: 0.5953}
- {airspeed_mps: 67.5, alpha_rad: 0.0672, pitch_trim_norm: -0.1423, throttle: 0.5988}
- {airspeed_mps: 70.0, alpha_rad: 0.059, pitch_trim_norm: -0.1167, throttle: 0.6073}
- {airspeed_mps: 72.5, alpha_rad: 0.0517, pitch_trim_norm: -0.0937, throttle: 0.6169}
- {airspeed_mps: 75.0, alpha_rad: 0.045, pitch_trim_norm: -0.073, throttle: 0.6293}
- {airspeed_mps: 77.5, alpha_rad: 0.039, pitch_trim_norm: -0.0543, throttle: 0.642}
- {airspeed_mps: 80.0, alpha_rad: 0.0335, pitch_trim_norm: -0.0372, throttle: 0.6556}
- {airspeed_mps: 82.5, alpha_rad: 0.0285, pitch_trim_norm: -0.0217, throttle: 0.6711}
- {airspeed_mps: 85.0, alpha_rad: 0.024, pitch_trim_norm: -0.0075, throttle: 0.687}
- {airspeed_mps: 87.5, alpha_rad: 0.0198, pitch_trim_norm: 0.0054, throttle: 0.7049}
- {airspeed_mps: 90.0, alpha_rad: 0.0159, pitch_trim_norm: 0.0173, throttle: 0.7261}
- {airspeed_mps: 92.5, alpha_rad: 0.0124, pitch_trim_norm: 0.0283, throttle: 0.7489}
- {airspeed_mps: 95.0, alpha_rad: 0.0091, pitch_trim_norm: 0.0384, throttle: 0.772}
- {airspeed_mps: 97.5, alpha_rad: 0.0061, pitch_trim_norm: 0.0477, throttle: 0.7954}
- {airspeed_mps: 100.0, alpha_rad: 0.0033, pitch_trim_norm: 0.0564, throttle: 0.8191}
- {airspeed_mps: 102.5, alpha_rad: 0.0007, pitch_trim_norm: 0.0644, throttle: 0.8431}
- {airspeed_mps: 105.0, alpha_rad: -0.0017, pitch_trim_norm: 0.0719, throttle: 0.8684}
- {airspeed_mps: 107.5, alpha_rad: -0.004, pitch_trim_norm: 0.079, throttle: 0.8946}
- {airspeed_mps: 110.0, alpha_rad: -0.0061, pitch_trim_norm: 0.0856, throttle: 0.921}
- {airspeed_mps: 112.5, alpha_rad: -0.0081, pitch_trim_norm: 0.0918, throttle: 0.9478}
- {airspeed_mps: 115.0, alpha_rad: -0.01, pitch_trim_norm: 0.0976, throttle: 0.9749}
