# Inner-loop data for JSBSim's stock Piper J-3 Cub (jsbsim.get_default_root_dir()/aircraft/J3Cub).
#   [JSB] measured on the stock model with JSBSim 1.3.3; [ours] our choice
model: J3Cub
stock: true
engine_start: true
prespin_propeller: false
mass_kg: 438.6               # [JSB]
surfaces:                    # signs as the Aerosonde's (measured: +aileron p > 0, +elevator q < 0, +rudder r < 0)
  elevator: {command_property: fcs/elevator-cmd-norm, trim_property: fcs/pitch-trim-cmd-norm}
  aileron: {command_property: fcs/aileron-cmd-norm, trim_property: fcs/roll-trim-cmd-norm}
  rudder: {command_property: fcs/rudder-cmd-norm, trim_property: fcs/yaw-trim-cmd-norm}
throttle: {command_property: fcs/throttle-cmd-norm, range: [0.0, 1.0]}
limits:
  max_bank_rad: 0.524          # [ours] 30 deg
  max_load_factor: 2.0         # [ours]
  alpha_max_rad: 0.22          # [ours]
  alpha_stall_rad: 0.30        # [ours]
  airspeed_envelope_mps: [22.0, 38.0]   # [ours] stall ~17 m/s, cruise ~33 m/s
  overspeed_mps: 55.0          # [ours]
  max_climb_rate_mps: 2.5      # [ours] ~450 ft/min
  max_descent_rate_mps: 2.5    # [ours]
autopilot:                     # [ours]
  bank_kp: 1.5
  p_max: 0.5
  p_kp: 0.6
  p_ki: 1.0
  n_kp: 0.1
  n_ki: 1.0
  q_kd: 0.3
  beta_kp: 1.0
  r_kd: 1.0
  acc_ki: 0.2
  acc_i_max: 2.0
  thr_kp: 0.2
  thr_ki: 0.05
  thr_climb_ff: 2.0
  rate_p_kp: 0.6
  rate_p_ki: 1.0
  rate_q_kp: 1.0
  rate_q_ki: 1.0
  rate_r_kp: 1.0
  rate_r_ki: 0.5
