"""The executor: open or closed loop over any Physics and Sensor, and the pose estimator.

- :mod:`~mobipulator.control.sensor`: the Sensor interface (``poll() -> [Measurement]``) and the
  simulated pose camera of the scenario's ``[sensing]`` table;
- :mod:`~mobipulator.control.registry`: the sensor registry (``SENSORS``; names and
  descriptions without importing a sensor);
- :mod:`~mobipulator.control.rendered_camera`: the whole camera chain in the loop (rendered
  frames, the real tracker);
- :mod:`~mobipulator.control.estimator`: an EKF on SE(2) x SE(2) (robot and sheet on the desk,
  optionally the wheels' speed gains) with latency compensation, outlier gating and camera loss;
- :mod:`~mobipulator.control.tracking`: the plan as a reference and the feedback law of the two
  differential drives;
- :mod:`~mobipulator.control.identification`: the servos' lag and dead band fitted online
  from the camera (and the servo front the estimate and the commands go through);
- :mod:`~mobipulator.control.gating`: the frame gate (one-frame jumps dropped, a run of them a
  camera fault);
- :mod:`~mobipulator.control.slip`: slip prediction with the nominal friction model;
- :mod:`~mobipulator.control.pose_math`: SE(2) on plain floats for the inner loop;
- :mod:`~mobipulator.control.executor`: :func:`run_closed_loop` and :func:`run_open_loop`,
  returning a :class:`~mobipulator.control.result.RunResult` (:mod:`.result`: also the event
  kinds); the closed loop coordinates roles with one job each (docs/layout.md):
  - :mod:`~mobipulator.control.options`: ``ExecutorOptions``, grouped by the role that reads
    them (budget, replanner, tracker, safety, estimation, corrector, finish);
  - :mod:`~mobipulator.control.drive`: one control step (the world, the estimate, the frame
    gate, the servo fit), the safety filter, ``RunStopped``;
  - :mod:`~mobipulator.control.recorder`: the run's trace, events and plans;
  - :mod:`~mobipulator.control.tracker`: following a plan inside its tube;
  - :mod:`~mobipulator.control.replanning`: plans through the planner registry, replans,
    the retreat;
  - :mod:`~mobipulator.control.recovery`: the recovery move (a small move back inside the
    constraints, at the start or mid-plan, certified by the planner's motion validator);
  - :mod:`~mobipulator.control.correction`: the corrective moves at the end;
  - :mod:`~mobipulator.control.arrival`: the honest finish (when arrival may be claimed);
- :mod:`~mobipulator.control.observer`: the listener a run tells as it happens (a live log).

The robot link, the live camera and the virtual Uno's world are the hardware side's
(:mod:`mobipulator.hardware`).
"""
