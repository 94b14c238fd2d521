"""The JSBSim properties the backend and ``fwformation vehicle`` read and write, and their columns.

One place for the layout of the ``raw`` read-out arrays (no heavy imports, so
the CLI can import it cheaply). The ground is JSBSim's default, the WGS-84
ellipsoid at sea level (the backend checks ``position/terrain-elevation-asl-ft``
is 0 at start), so the altitude above ground is ``position/h-sl-ft``: JSBSim's
``position/h-agl-ft`` agrees with it to a millimetre (0.7 mm at the default
origin, ``tests/integration/test_jsbsim.py``) and costs some 25 times as much to read (it
runs the ground callback), once per aircraft and FDM step.
"""

from fwformation.config.airframe import STANDARD_PROPERTIES

READ = (
    "position/lat-geod-rad",
    "position/long-gc-rad",
    "position/h-sl-ft",
    "velocities/v-north-fps",
    "velocities/v-east-fps",
    "velocities/v-down-fps",
    "attitude/phi-rad",
    "attitude/theta-rad",
    "attitude/psi-rad",
    "velocities/p-rad_sec",
    "velocities/q-rad_sec",
    "velocities/r-rad_sec",
    "velocities/vt-fps",
    "aero/alpha-rad",
    "aero/beta-rad",
    "accelerations/Nz",
    "forces/fbz-gear-lbs",
)
LAT, LON, H, VN, VE, VD, PHI, THE, PSI, P, Q, R, VT, ALPHA, BETA, NZ, GEAR = range(len(READ))
#: JSBSim's total wind of the step just flown: read at each control step with its own turbulence
#: (``turbulence_field: jsbsim``), when the recorded wind is not the one written
TOTAL_WIND = ("atmosphere/total-wind-north-fps", "atmosphere/total-wind-east-fps", "atmosphere/total-wind-down-fps")
#: the FCS inputs written every FDM step: JSBSim's standard ones, which airframe files must name (one table)
WRITE = tuple(STANDARD_PROPERTIES[n]["command_property"] for n in ("aileron", "elevator", "rudder", "throttle"))
#: the mean wind JSBSim adds to its own turbulence: fwformation.backends.atmosphere's wind, written every FDM step
#: when it varies in space or time
WIND_WRITE = ("atmosphere/wind-north-fps", "atmosphere/wind-east-fps", "atmosphere/wind-down-fps")
TERRAIN = "position/terrain-elevation-asl-ft"
