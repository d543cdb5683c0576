"""Open-loop control: a plan from speed maps and its checks.

``plan`` (Phase, Plan: the data and its TOML/JSON form), ``speeds`` (speed maps stacked into the
planner's matrix), ``lp`` (LP/MILP kernels), ``block`` / ``directions`` / ``feasibility`` (the
axis-block, any-direction and infeasibility parts of the planner), ``planner`` (plan_motion),
``request`` (the plan request file and run_plan_request), ``execute`` / ``verify`` (simulating a
plan), ``export`` (field program and phase table), ``coil_plan`` / ``coil_export`` (plans and
exports through a coil system), ``figures`` (Figs 9-11, speed maps).
"""
