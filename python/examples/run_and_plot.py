"""Load the twin, run the built-in suturing scenario with its log, and plot the tracking of two
joints (the paper's Fig. 13) from the log with matplotlib.

    python run_and_plot.py [--duration S] [--out tracking.png]
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

import fulcrum


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--out", default="tracking.png")
    a = p.parse_args()

    log = Path(tempfile.mkdtemp()) / "run.mcap"
    summary = fulcrum.run("suturing", duration=a.duration, log=log)
    for joint, s in summary["joints"].items():
        print(f"{joint:>7}: {s['rms_error']:.3f} {s['unit']} rms, {s['latency_ms']:.1f} ms "
              f"(paper {s['paper']['rms_error']} {s['unit']})")

    topics = fulcrum.read_log(log)
    t = topics["/slave/setpoint_js"]["log_time"]
    setpoint = topics["/slave/setpoint_js"]["position"]
    measured = topics["/slave/measured_js"]["position"]

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    for ax, k, scale, unit in ((axes[0], 0, 1e3, "mm"), (axes[1], 4, 180 / np.pi, "deg")):
        ax.plot(t, setpoint[:, k] * scale, label="setpoint")
        ax.plot(t, measured[:, k] * scale, label="measured", lw=0.8)
        ax.set_ylabel(f"{fulcrum.SERVO_JOINTS[k]} ({unit})")
        ax.legend(loc="upper right")
    axes[1].set_xlabel("time (s)")
    fig.suptitle(f"suturing on {summary['robot']}: setpoint and measurement (Fig. 13)")
    fig.savefig(a.out, dpi=120)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
