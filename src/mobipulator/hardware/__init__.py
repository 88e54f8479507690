"""The real robot and the simulated Uno: protocol, link, driver, calibration, firmware, adapters.

- :mod:`~mobipulator.hardware.protocol`: the serial protocol's frames (docs/PROTOCOL.md);
- :mod:`~mobipulator.hardware.link`: the serial link with XON/XOFF pacing and reset detection;
- :mod:`~mobipulator.hardware.driver`: a plan streamed to the board window by window;
- :mod:`~mobipulator.hardware.calibration`, :mod:`~mobipulator.hardware.calibration_fit`,
  :mod:`~mobipulator.hardware.calibration_procedure`,
  :mod:`~mobipulator.hardware.link_pulse_output`: the servo calibration, its fit and the
  interactive dialog;
- :mod:`~mobipulator.hardware.firmware`: build and flash the Uno firmware;
- :mod:`~mobipulator.hardware.simavr`, :mod:`~mobipulator.hardware.virtual_robot`: the real
  firmware in libsimavr, behind a pty with model servos;
- :mod:`~mobipulator.hardware.robot_link`: the robot link as a Physics for the closed loop
  (``RobotLinkPhysics``, ``ClockedSensor``, ``run_robot_closed_loop``);
- :mod:`~mobipulator.hardware.robot_camera`: the tracker on a live camera as a Sensor;
- :mod:`~mobipulator.hardware.virtual_world`: the simulated Uno's pulses moving a simulated desk;
- :mod:`~mobipulator.hardware.port_filter`: a serial port that drops or damages chosen frames (link
  faults on purpose, for tests and the fault benchmarks);
- :mod:`~mobipulator.hardware.board_clock`: a simulated Uno's own clock (when a host frame
  arrived, when the servos stopped), for tests and benchmarks that must not read the host's;
- :mod:`~mobipulator.hardware.wiring`: the wiring diagram.
"""
