"""Table 1 on run folders as they stand (no training first): for checking a recipe on
validation seeds while its runs are still training.

Usage: scripts/table1_runs.py CONFIG TSM_RUN SINGLE_STEP_RUN OUT [--seed S] [--prey P ...]
"""

import argparse

from matsm.experiments import table1
from matsm.experiments.runs import pair

parser = argparse.ArgumentParser()
parser.add_argument("config")
parser.add_argument("tsm_run")
parser.add_argument("single_step_run")
parser.add_argument("out")
parser.add_argument("--seed", type=int, default=100)
parser.add_argument("--prey", nargs="+", default=["evader"])
parser.add_argument("--rollouts", type=int, default=20)
args = parser.parse_args()
cfg = table1.load(args.config, out=args.out, seed=args.seed, prey=tuple(args.prey), rollouts=args.rollouts)
result = table1.run_models(cfg, pair(args.tsm_run, args.single_step_run))
table1.write(result, args.out)
print(table1.markdown(result))
