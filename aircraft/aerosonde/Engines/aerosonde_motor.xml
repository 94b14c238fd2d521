<?xml version="1.0"?>
<!--
  File:     aerosonde_motor.xml
  Purpose:  Electric motor for the fwformation Aerosonde-class UAV model.

  NOT from Beard & McLain.  The book's propulsion model (thrust from a
  fixed-pitch motor/propeller law in delta_t) has no JSBSim equivalent, so the
  propulsion is sized by us: 1500 W shaft power at full throttle.
  Sizing (see aircraft/README.md): with the book's linear drag polar the
  level-flight drag is 5.6 N at 20 m/s and 17.6 N at 35 m/s (100 m ISA,
  13.5 kg); with the aerosonde_prop tables the propeller runs at J ~ 0.69 and
  ~68 % efficiency in level flight, so shaft power is ~165 W at 20 m/s and
  ~900 W at 35 m/s -> trim throttle ~0.11 .. 0.60, leaving several m/s of
  climb margin at 25 m/s.

  JSBSim's electric engine delivers  P = power * throttle-pos-norm
  (no current/voltage model, no battery depletion).
-->
<electric_engine name="aerosonde_motor">
  <power unit="WATTS"> 1500.0 </power>
</electric_engine>
