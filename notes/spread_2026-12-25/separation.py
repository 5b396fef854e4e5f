"""Where two closed loops 10^-6 apart separate: Astrobee se3_robust_ri seed 3, 4 references, nominal plant.

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \
      .venv/bin/python notes/spread_2026-12-25/separation.py > notes/spread_2026-12-25/separation.txt
"""
import numpy as np

from eqtrack_ros.evaluation import protocol
from eqtrack_ros.systems import make_system

system = make_system("astrobee")
f = "policies/astrobee/se3_robust_ri/seed_3.json"
err = [np.sqrt(protocol.evaluate_policies(system, [f], n=4, plant="nominal", jitter=j).sq["position_cm"][0])
       for j in (None, (1e-6, 1))]
d = np.abs(err[0] - err[1])
for k in (1, 20, 50, 100, 200, 400, 800, 1200, 1600, 1999):
    print(f"t = {k * system.dt:6.2f} s  |d error| [cm] per reference: " + " ".join(f"{x:.2e}" for x in d[:, k])
          + "   error [cm]: " + " ".join(f"{x:.3f}" for x in err[0][:, k]))
