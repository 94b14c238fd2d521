# The paper's first example (Section VI), line case: 5 UAVs in a wedge on a
# straight line (omega_L = 0). By Corollary 1 every slot may keep the
# leader's attitude, so all slots use `attitude: identity` (R_bar = I): all
# UAVs point the same way. Theorem 2: with omega_L = 0 any distance is
# feasible (the c1 case).
name: paper-5-line
duration: 60.0
dt: 0.01
seed: 0
reference:
  v: 20.0
  omega: [0.0, 0.0, 0.0]
  initial: {position: [0, 0, -100], euler_deg: [0, 0, 90]}
controller: {kp: 0.5, ka: 1.0}
limits:
  leader:   {alpha: 0.11, v: [19, 21]}
  follower: {alpha: 0.5, v: [15, 25]}
agents:
  - {id: L, parents: []}
  - {id: F1, parents: [L], offset: [-20, -20, 0], attitude: identity,
     initial_error: {position: [5, -3, 2], euler_deg: [0, 5, -10]}}
  - {id: F2, parents: [L], offset: [-20, 20, 0], attitude: identity,
     initial_error: {position: [-4, 4, -2], euler_deg: [5, -5, 8]}}
  - {id: F3, parents: [F1, L], weights: [0.25], offset: [-25, -25, 0], attitude: identity,
     initial_error: {position: [3, 5, 1], euler_deg: [0, 0, 6]}}
  - {id: F4, parents: [F2, L], weights: [0.25], offset: [-25, 25, 0], attitude: identity,
     initial_error: {position: [-6, -2, 3], euler_deg: [0, -4, -6]}}
