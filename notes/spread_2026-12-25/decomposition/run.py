import yaml, subprocess, json, os, sys
base = yaml.safe_load(open('eqtrack_ros/plants/sets/realistic.yaml'))['astrobee']
terms = [k for k in base if k not in ('description','seed')]
out = {}
def ev(name, sec, who):
    f = f'notes/spread_2026-12-25/decomposition/{name}.yaml'
    yaml.safe_dump({'name': name, 'description': name, 'astrobee': sec}, open(f,'w'))
    j = f'notes/spread_2026-12-25/decomposition/{name}_{who}.json'
    arg = ['--policy','policies/astrobee/se3_robust_ri/seed_6.json'] if who=='pol' else ['--controller','geometric']
    subprocess.run(['.venv/bin/eqtrack','evaluate','--system','astrobee',*arg,'--plant',f,'--json',j],check=True,capture_output=True)
    d = json.load(open(j))
    return d
for t in terms:
    for mode in ('only','without'):
        sec = {'seed':0, **({t: base[t]} if mode=='only' else {k:v for k,v in base.items() if k not in (t,'description')})}
        for who in ('pol','geo'):
            d = ev(f'{mode}_{t}', sec, who)
            print(mode, t, who, round(d["rms_settled"]["position_cm"]["mean"],4), round(d["rms"]["position_cm"]["mean"],3), d["diverged"], flush=True)
            out[f'{mode}_{t}_{who}'] = d
json.dump(out, open('notes/spread_2026-12-25/decomposition/all.json','w'))
