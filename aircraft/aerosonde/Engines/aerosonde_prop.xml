<?xml version="1.0"?>
<!--
  File:     aerosonde_prop.xml
  Purpose:  Fixed-pitch 2-blade propeller, 20 in (0.508 m) diameter, for the
            fwformation Aerosonde-class UAV model.

  NOT from Beard & McLain; sized by us (see aircraft/README.md).
  The C_T(J) and C_P(J) tables are our own smooth quadratic fits of the shape
  of typical small fixed-pitch propellers (pitch/diameter ~ 0.6):
      C_T(J) = 0.100 - 0.050 J - 0.094 J^2    (zero thrust at J ~ 0.80)
      C_P(J) = 0.050 + 0.010 J - 0.075 J^2    (zero power  at J ~ 0.89)
  eta = C_T J / C_P peaks at ~0.75 near J = 0.6; level flight 18-40 m/s runs
  at J ~ 0.69 (eta ~ 0.68).  Beyond J ~ 0.8 the propeller windmills
  (negative thrust, and beyond J ~ 0.89 negative power).
  J = V / (n D), thrust = C_T rho n^2 D^4, power = C_P rho n^3 D^5 (JSBSim).

  ixx = 0.006 kg m^2 (a real 20 in propeller plus motor rotor is ~0.003).
  Chosen for JSBSim's trimmer: FGPropulsion::GetSteadyState time-marches the
  RPM equation with a 0.5 s step, and with the electric engine's constant
  power (torque P/omega, unbounded near 0 RPM) that iteration overshoots to
  0 RPM and never settles unless (a) the propeller already spins near its
  steady state when the trim starts and (b) ixx is large enough for the
  0.5 s step: 0.004 failed at 16-20 m/s, 0.005 / 0.006 / 0.008 trimmed
  every case 17-41 m/s, 50-2000 m.  With (a) done by tools/check_aircraft.py
  (prespin_propeller) no huge inertia is required (from 0 RPM the trims
  need ~0.06 kg m^2; 0.03 still fails them all).  Consequences in flight at
  120 Hz: thrust responds to throttle with a ~0.55 s time constant;
  gyroscopic momentum ixx*omega ~ 2.1 (20 m/s) .. 3.8 (35 m/s) N m s.
-->
<propeller name="aerosonde_prop">
  <ixx unit="KG*M2"> 0.006 </ixx>
  <diameter unit="M"> 0.508 </diameter>
  <numblades> 2 </numblades>
  <gearratio> 1.0 </gearratio>

  <table name="C_THRUST" type="internal">
    <tableData>
         0.00     0.1000
         0.05     0.0973
         0.10     0.0941
         0.15     0.0904
         0.20     0.0862
         0.25     0.0816
         0.30     0.0765
         0.35     0.0710
         0.40     0.0650
         0.45     0.0585
         0.50     0.0515
         0.55     0.0441
         0.60     0.0362
         0.65     0.0278
         0.70     0.0189
         0.75     0.0096
         0.80    -0.0002
         0.85    -0.0104
         0.90    -0.0211
         0.95    -0.0323
         1.00    -0.0440
         1.05    -0.0561
         1.10    -0.0687
         1.15    -0.0818
         1.20    -0.0954
         1.25    -0.1094
         1.30    -0.1239
    </tableData>
  </table>

  <table name="C_POWER" type="internal">
    <tableData>
         0.00     0.0500
         0.05     0.0503
         0.10     0.0503
         0.15     0.0498
         0.20     0.0490
         0.25     0.0478
         0.30     0.0463
         0.35     0.0443
         0.40     0.0420
         0.45     0.0393
         0.50     0.0363
         0.55     0.0328
         0.60     0.0290
         0.65     0.0248
         0.70     0.0203
         0.75     0.0153
         0.80     0.0100
         0.85     0.0043
         0.90    -0.0017
         0.95    -0.0082
         1.00    -0.0150
         1.05    -0.0222
         1.10    -0.0298
         1.15    -0.0377
         1.20    -0.0460
         1.25    -0.0547
         1.30    -0.0638
    </tableData>
  </table>
</propeller>
