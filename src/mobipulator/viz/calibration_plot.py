"""Plot of a servo calibration: fitted wheel speed against pulse width, with the measurements."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator.atomic import atomic_path
from mobipulator.hardware.calibration import Calibration
from mobipulator.hardware.calibration_fit import Measurement

WHEEL_NAMES = {
    1: "front-left (hand)",
    2: "front-right (hand)",
    3: "rear-left (foot)",
    4: "rear-right (foot)",
}


def plot_calibration(
    calibration: Calibration,
    measurements: Sequence[Measurement] = (),
    path: str | Path | None = None,
) -> Any:
    """Four panels, one per wheel: the fitted curve (wheel speed in rad/s, kinematic sign, against
    pulse width in us), the stop pulse, the knots and the measured speeds. Saves to ``path`` if
    given; returns the matplotlib figure."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=False, constrained_layout=True)
    for ax, servo in zip(axes.ravel(), calibration.servos, strict=True):
        lo, hi = servo.pulse_range_us
        p = np.linspace(lo, hi, 600)
        ax.plot(p, servo.wheel_speed(p), color="tab:blue", lw=1.8, label="fitted curve")
        knots = np.concatenate(
            [
                servo.stop_pulse_us - np.asarray(servo.below_stop.offset_us)[::-1],
                servo.stop_pulse_us + np.asarray(servo.above_stop.offset_us)[1:],
            ]
        )
        ax.plot(
            knots, servo.wheel_speed(knots), "s", ms=3.5, color="tab:blue", alpha=0.7, label="knots"
        )
        rows = [m for m in measurements if m.wheel == servo.wheel]
        moving = [m for m in rows if m.direction != "still"]
        if moving:
            ax.plot(
                [m.pulse_us for m in moving],
                [m.wheel_speed_rad_s for m in moving],
                ".",
                color="tab:orange",
                ms=4,
                alpha=0.6,
                label="measured",
            )
        still = [m.pulse_us for m in rows if m.direction == "still"]
        if still:
            ax.plot(still, np.zeros(len(still)), "x", color="tab:green", ms=6, label="still")
        ax.axvline(servo.stop_pulse_us, color="0.5", lw=0.8, ls="--")
        ax.axhline(0.0, color="0.5", lw=0.6)
        top = max(servo.above_stop.max_speed_rad_s, servo.below_stop.max_speed_rad_s)
        ax.set_ylim(-1.35 * top, 1.35 * top)
        mount = "direct" if servo.mounting_sign > 0 else "mirrored"
        ax.set_title(
            f"wheel {servo.wheel} {WHEEL_NAMES[servo.wheel]}: stop "
            f"{servo.stop_pulse_us:.1f} us, {mount}",
            fontsize=10,
        )
        ax.set_xlabel("pulse width [us]")
        ax.set_ylabel("wheel speed [rad/s] (+ = forward)")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="upper left")
    fig.suptitle(f"servo calibration: {calibration.source}", fontsize=10)
    if path is not None:
        try:
            with atomic_path(path) as tmp:
                fig.savefig(tmp, dpi=110)
        finally:
            plt.close(fig)
    return fig
