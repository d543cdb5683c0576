"""The application layer: the top-level jobs the CLI runs, one module each.

``simulate`` and ``sweep`` (one robot, a parameter sweep), ``plan`` (plan and verify a request),
``reproduce`` (the paper, Figs 3-11 and report.md), ``paper`` (the studies' figures and comparison),
``design`` / ``design_md`` (a design run and its report), ``coils`` (the coil systems' report
section), ``closed_loop`` (the Monte Carlo run of the closed loop and its report). Library packages
below (physics, solver, simulation, studies, coils, control, design) never import this one.
"""
