import sys, numpy as np
from eqtrack_ros.systems import make_system
from eqtrack_ros.evaluation.protocol import evaluate_policies
from eqtrack_ros.evaluation.robustness import axis_model
system = make_system("quadrotor")
ev = evaluate_policies(system, sys.argv[1:], plant=axis_model(system, "mass", 0.7))
t = ev.times; sq = ev.sq["position_cm"]
for i, f in enumerate(sys.argv[1:]):
    for j in range(sq.shape[1]):
        e = np.sqrt(sq[i, j])
        bad = np.where(~(e < 50))[0]
        if len(bad):
            print(f, "ref", j, "error >50 cm from t =", t[bad[0]], "; error at 1,2,3,5 s:", [round(float(e[np.searchsorted(t, x)]), 1) for x in (1, 2, 3, 5)])
