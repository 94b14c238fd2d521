# Inner-loop data for JSBSim's stock c172p, written by `fwformation tune c172p`
# (fwformation/backends/jsbsim/tune.py): identified on the open-loop model, gains by loop shaping,
# limits from the trim data; nothing here is tuned by hand. SI units, angles in rad.
# identified: trims 25-67.5 m/s, mass 852.8 kg, design speed 41.5 m/s;
#   thrust 3671.3 N per unit throttle, lag (63 %) 1.49 s; roll mode 0.16 s, 0.84 rad/s per aileron;
#   short period 5.79 rad/s, damping 0.64, -1.92 g per elevator; yaw -0.33 rad/s and 0.17 rad per rudder
#   drag due to sideslip (rudder 0.1, 0.2, 0.3, 0.5): +82 N at 0.029 rad, +166 N at 0.057 rad, +251 N at 0.086 rad, +424 N at 0.142 rad
# check flight (3 aircraft, level turn, 30 s): worst follower 0.082 m RMS over the second half
model: c172p
stock: true
engine_start: true
engine_start_after_ic: false
prespin_propeller: false
mass_kg: 852.75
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
  alpha_max_rad: 0.2206
  alpha_stall_rad: 0.2806
  alpha_min_rad: -0.1
  min_airspeed_mps: 26.16
  airspeed_envelope_mps: [30.0, 63.0]
  overspeed_mps: 72.4
  max_climb_rate_mps: 7.19
  climb_rate_table:
  - [30.0, 4.079]
  - [41.0, 7.16]
  - [52.0, 7.738]
  - [63.0, 4.824]
  max_descent_rate_mps: 4.66
  descent_rate_table:
  - [30.0, 3.239]
  - [41.0, 4.518]
  - [52.0, 7.397]
  - [63.0, 11.78]
autopilot: {bank_kp: 2.5, p_max: 0.4176, p_kp: 1.197, p_ki: 7.484, n_kp: 0.2609, n_ki: 1.51, q_kd: 0.3316, beta_kp: 1.783,
  r_kd: 0.9048, acc_ki: 0.2, acc_i_max: 2.0, thr_kp: 0.2494, thr_ki: 0.01871, thr_climb_ff: 2.278, thr_kd: 0.2323, rate_p_kp: 1.197,
  rate_p_ki: 7.484, rate_q_kp: 1.105, rate_q_ki: 6.397, rate_r_kp: 0.9048, rate_r_ki: 0.4524}
energy: {schedule_airspeed_mps: 41.55, airspeed_margin_mps: 1.0, te_ff: 2.278, v_bw: 0.5369, te_kp: 2.278, te_ki: 0.3417,
  acc_ki: 0.6, alpha_kp: 9.545, slip_max: 0.1423, slip_span: 0.1156}
trims:
- {airspeed_mps: 25.0, alpha_rad: 0.2525, pitch_trim_norm: -0.3373, throttle: 0.7337}
- {airspeed_mps: 27.5, alpha_rad: 0.1836, pitch_trim_norm: -0.2464, throttle: 0.6764}
- {airspeed_mps: 30.0, alpha_rad: 0.1323, pitch_trim_norm: -0.1578, throttle: 0.6306}
- {airspeed_mps: 32.5, alpha_rad: 0.1007, pitch_trim_norm: -0.0992, throttle: 0.5927}
- {airspeed_mps: 35.0, alpha_rad: 0.0873, pitch_trim_norm: -0.0671, throttle: 0.6013}
- {airspeed_mps: 37.5, alpha_rad: 0.0688, pitch_trim_norm: -0.0232, throttle: 0.5947}
- {airspeed_mps: 40.0, alpha_rad: 0.0535, pitch_trim_norm: 0.0208, throttle: 0.5967}
- {airspeed_mps: 42.5, alpha_rad: 0.0406, pitch_trim_norm: 0.0653, throttle: 0.6125}
- {airspeed_mps: 45.0, alpha_rad: 0.0298, pitch_trim_norm: 0.1037, throttle: 0.6316}
- {airspeed_mps: 47.5, alpha_rad: 0.0206, pitch_trim_norm: 0.1368, throttle: 0.6525}
- {airspeed_mps: 50.0, alpha_rad: 0.0127, pitch_trim_norm: 0.1654, throttle: 0.6755}
- {airspeed_mps: 52.5, alpha_rad: 0.0059, pitch_trim_norm: 0.1902, throttle: 0.6991}
- {airspeed_mps: 55.0, alpha_rad: 0.0, pitch_trim_norm: 0.2117, throttle: 0.7219}
- {airspeed_mps: 57.5, alpha_rad: -0.0053, pitch_trim_norm: 0.2309, throttle: 0.7466}
- {airspeed_mps: 60.0, alpha_rad: -0.0099, pitch_trim_norm: 0.2476, throttle: 0.7705}
- {airspeed_mps: 62.5, alpha_rad: -0.0139, pitch_trim_norm: 0.2624, throttle: 0.7937}
- {airspeed_mps: 65.0, alpha_rad: -0.0176, pitch_trim_norm: 0.2754, throttle: 0.8167}
- {airspeed_mps: 67.5, alpha_rad: -0.0208, pitch_trim_norm: 0.2869, throttle: 0.8415}
