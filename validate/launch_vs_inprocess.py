#!/usr/bin/env python3
"""The chain in one process (``bev run``) against the same chain as five processes
(``ros2 launch bev_energy_model pipeline.launch.py``): the EKF's SOC error against the truth pack,
the share inside its 3 sigma, and the EKF's time-base restarts, on the same drive with an ideal
pack (the model and the truth pack equal: the estimate should follow the truth exactly).

Usage (in a shell that sourced env.sh; needs the ROS 2 tools, see README "Set-up"):

    python validate/launch_vs_inprocess.py [--cycle udds] [--out out/launch_vs_inprocess]

Both runs are at max speed.  The errors come from ``bev report`` (report/summary.py, the same
numbers every report shows); the restarts from the soc_ekf node's last /diagnostics in each bag.
Issue 12 measured, before the stamp ordering of the EKF's inputs: in-process 0.0000 / 100 % /
0 restarts, launch RMSE 0.0020 (max 0.0093), 93.5 %, 926-1021 restarts.
"""

import argparse
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import time

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'bev_energy_model'))

DIAG = 'diagnostics:diagnostic_msgs/msg/DiagnosticArray'


def _run(cmd, log):
    t0 = time.monotonic()
    with open(log, 'w') as fh:
        rc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT).returncode
    wall = time.monotonic() - t0
    if rc != 0:
        sys.exit(f'{" ".join(cmd)} failed ({rc}); log: {log}')
    return wall


def _figures(bag: Path, out: Path):
    from bev_energy_model.bag import BagReader
    from bev_energy_model.nodes.diagnostics import values_of

    rep = out / f'{bag.name}_report'
    _run(
        [sys.executable, '-m', 'bev_energy_model.cli', 'report', str(bag), '--out', str(rep)],
        out / f'{bag.name}_report.log',
    )
    s = json.loads((rep / 'summary.json').read_text())
    e = s['soc_error']['ekf']
    restarts = steps = None
    with BagReader(bag) as r:
        counts = {t: i.count for t, i in r.topics.items()}
        for m in r.messages(topics=['/diagnostics'], deserialize=True):
            for st in m.msg.status:
                if st.hardware_id == 'soc_ekf':
                    v = values_of(st)
                    restarts, steps = v.get('time_base_restarts'), v.get('model_current_steps')
    return {
        'rmse': e['rmse'],
        'max_abs': e['max_abs'],
        'inside_3sigma': e['within_3sigma_fraction'],
        'time_base_restarts': restarts,
        'model_current_steps': steps,
        'soc_estimates': counts.get('/soc_estimate'),
        'drive_samples': counts.get('/drive_sample'),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--cycle', default='udds')
    ap.add_argument('--out', default=str(REPO / 'out' / 'launch_vs_inprocess'))
    args = ap.parse_args()
    if shutil.which('ros2') is None:
        sys.exit('ros2 is not installed (make setup with the tools sources, or a stock Jazzy)')
    out = Path(args.out)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

    from bev_energy_model.pipeline.registry import RECORDED

    inproc, launched = out / 'inprocess', out / 'launch'
    w1 = _run(
        [
            sys.executable,
            '-m',
            'bev_energy_model.cli',
            'run',
            '--cycle',
            args.cycle,
            '--scenario',
            'ideal',
            '--max-speed',
            '--out',
            str(inproc),
            '-p',
            f'recorder:topics:={",".join(RECORDED + (DIAG,))}',
        ],
        out / 'inprocess.log',
    )
    w2 = _run(
        [
            'ros2',
            'launch',
            'bev_energy_model',
            'pipeline.launch.py',
            f'cycle:={args.cycle}',
            'max_speed:=true',
            f'record:={launched}',
        ],
        out / 'launch.log',
    )
    rows = [
        ('in process (bev run)', w1, _figures(inproc, out)),
        ('5 processes (ros2 launch)', w2, _figures(launched, out)),
    ]
    print(f'cycle {args.cycle}, ideal pack, max speed; bags in {out}')
    print(
        f'{"layout":<27} {"SOC RMSE":>9} {"max |err|":>10} {"in 3 sigma":>10} '
        f'{"restarts":>8} {"fallback":>8} {"estimates":>9} {"wall s":>7}'
    )
    for name, wall, f in rows:
        print(
            f'{name:<27} {f["rmse"]:>9.6f} {f["max_abs"]:>10.6f} {f["inside_3sigma"]:>10.1%} '
            f'{f["time_base_restarts"]!s:>8} {f["model_current_steps"]!s:>8} '
            f'{f["soc_estimates"]!s:>9} {wall:>7.1f}'
        )
    (out / 'figures.json').write_text(json.dumps({n: f for n, _, f in rows}, indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
