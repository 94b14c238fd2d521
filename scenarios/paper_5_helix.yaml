# The paper's first example (Section VI), helix case: 5 UAVs, wedge, a DAG
# with two-parent nodes (the paper's Figure 4 is not given in the text).
#
# The reference is a genuine helix: omega has a component along v
# (omega_x = -0.01 rad/s), so the root climbs at 20 sin(5.7 deg) = 2 m/s on a
# circle of radius 199 m. (omega = (0, q, r) with omega_x = 0 would be a
# tilted circle, Corollary 1's case.) The slots' attitudes come from
# Theorem 1 (R_bar is not the identity).
#
# Theorem 2: |omega_L| = 0.1005 <= alpha_L = 0.11 rad/s. Level-1 followers
# (parent L, v in [19, 21]) with v in [15, 25] get c2 = min(25-21, 19-15)/0.11
# = 36.4 m >= |p_bar| = 28.3 m. Level-2 followers (virtual parent between L
# and F1 or F2, v in [15, 25]) with v in [11, 29] get c2 = 36.4 m >=
# |p_bar| = 35.4 m. `fwformation check` prints these numbers.
name: paper-5-helix
duration: 60.0
dt: 0.01
seed: 0
reference:
  v: 20.0
  omega: [-0.01, 0.0, 0.1]
  initial: {position: [0, 0, -100], euler_deg: [0, 0, 90]}
controller: {kp: 0.5, ka: 1.0}
limits:
  leader:   {alpha: 0.11, v: [19, 21]}
  follower: {alpha: 0.5, v: [15, 25]}
agents:
  - {id: L, parents: []}
  - {id: F1, parents: [L], offset: [-20, -20, 0],
     initial_error: {position: [5, -3, 2], euler_deg: [0, 5, -10]}}
  - {id: F2, parents: [L], offset: [-20, 20, 0],
     initial_error: {position: [-4, 4, -2], euler_deg: [5, -5, 8]}}
  # two parents: the virtual parent sits a quarter of the way from F1 to L
  - {id: F3, parents: [F1, L], weights: [0.25], offset: [-25, -25, 0],
     limits: {alpha: 0.5, v: [11, 29]},
     initial_error: {position: [3, 5, 1], euler_deg: [0, 0, 6]}}
  - {id: F4, parents: [F2, L], weights: [0.25], offset: [-25, 25, 0],
     limits: {alpha: 0.5, v: [11, 29]},
     initial_error: {position: [-6, -2, 3], euler_deg: [0, -4, -6]}}
