# Inner-loop data for JSBSim's stock J3Cub, written by `fwformation tune J3Cub`
# (fwformation/backends/jsbsim/tune.py): identified on the open-loop model, gains by loop shaping,
# limits from the trim data; nothing here is tuned by hand. SI units, angles in rad.
# identified: trims 20-45 m/s, mass 438.7 kg, design speed 29.8 m/s;
#   thrust 1156.3 N per unit throttle, lag (63 %) 1.02 s; roll mode 0.09 s, 1.13 rad/s per aileron;
#   short period 5.61 rad/s, damping 0.99, -0.83 g per elevator; yaw -0.82 rad/s and 0.47 rad per rudder
#   drag due to sideslip (rudder 0.1, 0.2, 0.3, 0.5): +125 N at 0.074 rad, +247 N at 0.147 rad, +366 N at 0.218 rad, +1134 N at 0.355 rad
# check flight (3 aircraft, level turn, 30 s): worst follower 0.061 m RMS over the second half
model: J3Cub
stock: true
engine_start: true
engine_start_after_ic: false
prespin_propeller: false
mass_kg: 438.72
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
  alpha_max_rad: 0.1631
  alpha_stall_rad: 0.2931
  alpha_min_rad: -0.1
  min_airspeed_mps: 20.0
  airspeed_envelope_mps: [24.0, 40.5]
  overspeed_mps: 46.6
  max_climb_rate_mps: 2.98
  climb_rate_table:
  - [24.0, 2.452]
  - [29.5, 2.993]
  - [35.0, 2.753]
  - [40.5, 1.799]
  max_descent_rate_mps: 2.27
  descent_rate_table:
  - [24.0, 1.407]
  - [29.5, 2.219]
  - [35.0, 3.821]
  - [40.5, 5.81]
autopilot: {bank_kp: 3.2, p_max: 0.564, p_kp: 0.6383, p_ki: 7.093, n_kp: 0.5989, n_ki: 3.359, q_kd: 0.5456, beta_kp: 0.6401,
  r_kd: 0.3652, acc_ki: 0.2, acc_i_max: 2.0, thr_kp: 0.5952, thr_ki: 0.04464, thr_climb_ff: 3.721, thr_kd: 0.3794, rate_p_kp: 0.6383,
  rate_p_ki: 7.093, rate_q_kp: 1.819, rate_q_ki: 10.2, rate_r_kp: 0.3652, rate_r_ki: 0.1826}
energy: {schedule_airspeed_mps: 29.77, airspeed_margin_mps: 1.0, te_ff: 3.721, v_bw: 0.7843, te_kp: 3.721, te_ki: 0.5581,
  acc_ki: 0.6, alpha_kp: 10.42, slip_max: 0.25, slip_span: 0.4701}
trims:
- {airspeed_mps: 20.0, alpha_rad: 0.0712, pitch_trim_norm: -0.4559, throttle: 0.526}
- {airspeed_mps: 22.5, alpha_rad: 0.0416, pitch_trim_norm: -0.2299, throttle: 0.5046}
- {airspeed_mps: 25.0, alpha_rad: 0.0202, pitch_trim_norm: -0.0583, throttle: 0.5065}
- {airspeed_mps: 27.5, alpha_rad: 0.0043, pitch_trim_norm: 0.0682, throttle: 0.5319}
- {airspeed_mps: 30.0, alpha_rad: -0.0123, pitch_trim_norm: 0.1644, throttle: 0.5738}
- {airspeed_mps: 32.5, alpha_rad: -0.0276, pitch_trim_norm: 0.2759, throttle: 0.6234}
- {airspeed_mps: 35.0, alpha_rad: -0.0397, pitch_trim_norm: 0.3515, throttle: 0.6735}
- {airspeed_mps: 37.5, alpha_rad: -0.0495, pitch_trim_norm: 0.4209, throttle: 0.7255}
- {airspeed_mps: 40.0, alpha_rad: -0.0575, pitch_trim_norm: 0.4769, throttle: 0.779}
- {airspeed_mps: 42.5, alpha_rad: -0.0641, pitch_trim_norm: 0.5226, throttle: 0.8367}
- {airspeed_mps: 45.0, alpha_rad: -0.0697, pitch_trim_norm: 0.5605, throttle: 0.9096}
