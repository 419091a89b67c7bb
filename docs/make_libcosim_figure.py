"""Draw docs/libcosim_semantics.png: the circle task's normal force with the G-nominal and G-robust gains,
with resolved feedthrough (our master's default) and delayed feedthrough (libcosim, ``--feedthrough delay``).

The curves are the monolithic reference with ``cosimulation.feedthrough`` = resolve / delay, the ground truth
of each semantics (tests/test_libcosim.py checks libcosim and our master against them).

    python docs/make_libcosim_figure.py [--stop-time 13.005] [--out docs/libcosim_semantics.png]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from coopfmu.scenarios import get_scenario  # noqa: E402
from foundation.signals import circle as sig  # noqa: E402

CASES = [("nominal", "resolve"), ("nominal", "delay"), ("robust", "resolve"), ("robust", "delay")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stop-time", type=float, default=13.005)
    parser.add_argument("--out", default=str(Path(__file__).with_name("libcosim_semantics.png")))
    args = parser.parse_args()
    sc = get_scenario("circle")
    lam = sig.column(sig.CONTACT_COMPONENT, sig.contact_port(1, "lambda"))
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.2), sharex=True, dpi=80)
    for ax, gains in zip(axes, ("nominal", "robust")):
        for g, feedthrough in CASES:
            if g != gains:
                continue
            params = sc.load_params([f"gains={gains}", f"feedthrough={feedthrough}"])
            series = sc.run_reference(params, None, args.stop_time).series
            ax.plot(series["time"], series[lam], lw=0.9,
                    label=f"{feedthrough} ({'our master' if feedthrough == 'resolve' else 'libcosim, --feedthrough delay'})")
        ax.axhline(float(params["task"]["squeeze_force_N"]), color="0.6", lw=0.6, ls="--")
        ax.set_ylabel("λ₁ (A465) [N]")
        ax.set_title(f"G-{gains} gains" + (" (K_R / 3, spec §5.6)" if gains == "robust" else " (spec §5.6)"), fontsize=10)
        ax.set_ylim(0, 25 if gains == "nominal" else 14)
        ax.legend(fontsize=8, loc="upper left")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(args.out)
    print(args.out)


if __name__ == "__main__":
    main()
