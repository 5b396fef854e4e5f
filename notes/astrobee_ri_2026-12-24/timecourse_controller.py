import sys
import numpy as np
from eqtrack_ros.evaluation.protocol import evaluate_controller
from eqtrack_ros.controllers import make_controller
from eqtrack_ros.systems import make_system
system = make_system(sys.argv[1])
for plant in ["nominal", "realistic"]:
    ev = evaluate_controller(make_controller(system, sys.argv[2] if len(sys.argv) > 2 else None), n=10, plant=plant)
    sq = ev.sq["position_cm"]; t = ev.times
    print(plant, " ".join(f"{lo}-{hi}:{np.sqrt(sq[0][:, (t>=lo)&(t<hi)].mean()):.3f}" for lo, hi in [(0,5),(5,10),(10,20),(20,40),(40,70),(70,100)]))
