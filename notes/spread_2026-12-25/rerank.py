"""select-default's steps 2-3 for Astrobee's admissible se3_robust_ri files, ranked on the mean over the protocol's
draw and bench/metric_spread.py's four jittered draws instead of the protocol's draw alone (the se3 files settle
at >= 1.0 cm and are never within 10 %).

    python3 notes/spread_2026-12-25/rerank.py > notes/spread_2026-12-25/rerank.txt
"""
import json

import numpy as np

d = json.load(open("notes/spread_2026-12-25/astrobee_se3_robust_ri_realistic.json"))
dep = json.load(open("policies/astrobee/deployed.json"))
admissible = {c["policy"] for c in dep["candidates"] if c["admissible"] and not c.get("sweep_diverged")}
rows = []
for r in d["per_seed"]:
    f = f"se3_robust_ri/seed_{r['seed']}.json"
    if f in admissible:
        settled = [r["settled"]["protocol"]] + r["settled"]["draws"]
        full = [r["full"]["protocol"]] + r["full"]["draws"]
        rows.append((f, np.mean(settled), np.mean(full), settled[0], full[0]))
best = min(x[1] for x in rows)
for f, ms, mf, ps, pf in sorted(rows, key=lambda x: x[1]):
    print(f"{f}: mean of 5 draws settled {ms:.4f} full {mf:.3f} cm | protocol {ps:.4f} {pf:.3f}"
          + ("  (within 10 %)" if ms <= 1.1 * best else ""))
print("chosen on the 5-draw means:", min((x for x in rows if x[1] <= 1.1 * best), key=lambda x: x[2])[0])
