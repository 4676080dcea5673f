"""The measurement behind "position first" after a failure (docs/pose-task.md): orientation
rows at weight W in the dynamics QP while a joint is failed and no recovery plan is tracked.

    git apply docs/pose/failed-orientation-weight.patch   # on 68ae3d2 or later, not committed
    python docs/pose/failed_orientation_run.py W SEED OUT.json

The pose task of `uosc-experiments pose --failures 24 --seed SEED` (the same cases, the
default controller, the live mask delay) with task.failed_orientation_weight = W.
"""
import json, math, sys
import numpy as np
import uosc_ros.experiments.pose_failures as pf
from uosc_ros.experiments.random_grid import random_cases
from uosc_ros.experiments.robots import arm_model
from uosc_ros.task_space import angle_between
w = float(sys.argv[1]); seed = int(sys.argv[2]); out = sys.argv[3]
orig = pf.load_controller_config
def patched(**kw):
    if kw.get('task', {}).get('space') == 'pose':
        kw['task'] = {**kw['task'], 'failed_orientation_weight': w}
    return orig(**kw)
pf.load_controller_config = patched
res = []
for case in random_cases({'after': pf.AFTER, 'fail_time': pf.FAIL_TIME}, 24, seed):
    model = arm_model(case['robot'])
    start = model.ee_placement(np.array(case['start_q']))
    _, q = pf._run(case, 'pose', None)
    p = model.ee_placement(q)
    d = float(np.linalg.norm(p.translation - start.translation))
    a = angle_between(p.rotation, start.rotation)
    res.append({'case': case['name'], 'pos': d, 'ori': a})
    print(case['name'], f'{100*d:.2f} cm {math.degrees(a):.1f} deg', flush=True)
    json.dump(res, open(out, 'w'))
