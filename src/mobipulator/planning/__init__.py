"""Planners (search, seed policy), their budgets and registry, and the checks they share.

- :mod:`.base`: what every planner returns (:class:`~.base.PlanningResult`), the Planner
  protocol, :func:`~.base.make_planner`; :mod:`.registry`: the planner registry;
  :mod:`.budget`: wall-clock or work budgets (the same plan at any load);
- the search planner: :mod:`.search` (Hybrid A* over carries and regrasps) and its parts:
  :mod:`.primitives`, :mod:`.grasps`, :mod:`.motion_check`, :mod:`.sheet_track`,
  :mod:`.sheet_search`, :mod:`.metrics` (costs and weights); :mod:`.shortcut` (the plan
  shortcut pass); :mod:`.warm` (warm-started replans);
- the seed paper's policy: :mod:`.seed_policy`, :mod:`.seed_path`, :mod:`.seed_maneuvers`;
- shared: :mod:`.feasibility`, :mod:`.reachability` (infeasible at once),
  :mod:`.reeds_shepp`, :mod:`.reeds_shepp_batch`, :mod:`.reeds_shepp_words` (the Reeds-Shepp
  space; the compiled kernels ``_rs_kernel``, ``_motion_kernel`` and ``_sheet_kernel`` are
  optional);
- task generators for tests and benchmarks: :mod:`.search_tasks`, :mod:`.hard_tasks`.
"""
