"""How a learnt controller's filter state grows over a long flight (docs/experiments/paper-preset.md): each
controller flown in lockstep for SECONDS towards a fixed hover goal, with its policy sampled as the paper's
collection samples it (or its mean with --mean). Every few seconds it prints the norm of the filtered z and the
spectral radius of the transition's A_t = sum_i alpha_t^(i) A^(i) at that step (alpha_t = sigmoid(W s_t + b),
learner/model/vld.py), until the flight ends, or the controller's actions stop being finite and the loop lands.

    .venv/bin/python docs/experiments/scripts/paper_filter_growth.py CONTROLLER.pt --config mocapvel --yaw on
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from harness.flight import FlightError, fly
from harness.sim import Start
from learner.onboard.control import ControlLimits
from learner.onboard.loop import LoopConfig


@torch.no_grad()
def radius(filt, s: torch.Tensor) -> float:
    """The spectral radius of A_t for the filter's s_t (nan once s is not finite)."""
    if not torch.isfinite(s).all():
        return float("nan")
    alpha = torch.sigmoid(filt.alpha(s))[0]
    return float(np.abs(np.linalg.eigvals(torch.einsum("m,mij->ij", alpha, filt.A).numpy())).max())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("controllers", nargs="+")
    parser.add_argument("--config", default="mocapvel")
    parser.add_argument("--yaw", choices=("off", "on"), default="off")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--every", type=float, default=5.0, help="seconds between printed norms")
    parser.add_argument("--mean", action="store_true", help="fly the policy's mean, not a sample")
    args = parser.parse_args()
    goal = np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    for controller in args.controllers:
        for seed in args.seeds:
            loops, norms = [], []

            def on_step(rec, window, norms=norms, loops=loops) -> None:
                ctrl = loops[0].controller
                if ctrl.z is not None:  # None until the filter's first window is in
                    norms.append((rec.t_s, float(ctrl.z.norm()), radius(ctrl.filter, ctrl.s)))

            loop_config = LoopConfig(config=args.config, limits=ControlLimits(yaw_enabled=args.yaw == "on"))
            try:
                fly(controller, loop_config, Start(position_m=(0.5, -0.5, None)), goal, args.seconds, seed=seed,
                    on_step=on_step, on_loop=loops.append, sample=not args.mean)  # fmt: skip
                end = f"landed: {loops[0].controller_fault}" if loops[0].controller_fault else "flew to the end"
            except FlightError as e:
                end = f"FlightError: {e}"
            t0 = norms[0][0] if norms else 0.0
            shown = [f"{t - t0:.0f} s {n:.3g} ({r:.2f})" for t, n, r in norms[:: max(1, round(args.every / 0.072))]]
            last = f"{norms[-1][1]:.3g} ({norms[-1][2]:.2f})"
            print(f"{controller} seed {seed}: |z| (rho(A_t)) " + ", ".join(shown) + f"; last {last} ({end})")


if __name__ == "__main__":
    main()
