"""Closed-loop control: re-plan from tracked positions and learn each robot's speed map.

``plant`` (the plant interface: simulated robots with scatter and tracker noise, replayed lab
logs), ``twin`` (the nominal digital twin), ``estimator`` (the learned speed maps), ``controller``
(the receding-horizon loop, run_closed_loop), ``coil_loop`` (the loop through a coil system),
``montecarlo`` (seeded trials of closed against open loop).
"""
