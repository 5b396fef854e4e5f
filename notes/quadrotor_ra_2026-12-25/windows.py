import sys, numpy as np
from eqtrack_ros.systems import make_system as get_system
from eqtrack_ros.evaluation.protocol import evaluate_policies, evaluate_controller
from eqtrack_ros.plants import load_plant
sysname, plant = sys.argv[1], sys.argv[2]
files = sys.argv[3:]
system = get_system(sysname)
pl = plant
ev = evaluate_policies(system, files, plant=pl)
t = ev.times
wins = [(10,20),(20,40),(40,70),(70,100)]
sq = ev.sq["position_cm"] if "position_cm" in ev.sq else ev.sq[list(ev.sq)[0]]
for i, f in enumerate(files):
    print(f, ["%.3f" % np.sqrt(sq[i][:, (t>=a)&(t<b)].mean()) for a,b in wins])
if "--geo" in sys.argv[0:0] or True:
    from eqtrack_ros.controllers import make_controller
    evg = evaluate_controller(make_controller(system, "geometric"), plant=pl)
    sqg = evg.sq["position_cm"]
    print("geometric", ["%.4f" % np.sqrt(sqg[0][:, (t>=a)&(t<b)].mean()) for a,b in wins])
