"""Measure torch CPU throughput for 1 and 2 threads under an OMP wait policy (run once per policy, fresh process).

    OMP_WAIT_POLICY=PASSIVE python scripts/measure_threads.py
    OMP_WAIT_POLICY=ACTIVE  python scripts/measure_threads.py

Prints the median time of a small conv stack and of a batch of matmuls (the two kinds of work of the detector and the
predictor) per thread count. The result chose the defaults of ``perception.runtime``.
"""

from __future__ import annotations

import os

import torch

from simval.bench.common import time_call


def main() -> None:
    g = torch.Generator().manual_seed(0)
    convs = torch.nn.Sequential(*[torch.nn.Conv2d(64, 64, 3, padding=1) for _ in range(4)]).eval()
    image = torch.randn(1, 64, 96, 128, generator=g)
    a, b = torch.randn(64, 256, 256, generator=g), torch.randn(64, 256, 256, generator=g)
    policy = os.environ.get("OMP_WAIT_POLICY", "(unset)")
    for threads in (1, 2):
        torch.set_num_threads(threads)
        with torch.no_grad():
            t_conv = time_call(lambda: convs(image), repeats=7).median_s
            t_mm = time_call(lambda: torch.bmm(a, b), repeats=7).median_s
        print(f"OMP_WAIT_POLICY={policy:8s} threads={threads}  conv {t_conv * 1e3:7.1f} ms   bmm {t_mm * 1e3:7.1f} ms")


if __name__ == "__main__":
    main()
