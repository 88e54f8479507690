"""The real robot: serial protocol, link, driver, servo calibration, firmware build."""
