#!/usr/bin/env bash
# Every speed and memory benchmark in one run, on one machine: the source of the tables in
# benchmarks/README.md. Run on an idle machine (the load is printed); ~10 minutes on 2 cores.
#
#   bash benchmarks/run_all.sh | tee runs/benchmarks.txt
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
echo "# $(date -u +%F' '%T) UTC, $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg)"
"$PY" -c "import torch; print('# torch', torch.__version__, '| threads', torch.get_num_threads(), '|', torch.backends.cpu.get_cpu_capability())"
echo; echo "## render_speed"; "$PY" benchmarks/render_speed.py --pairs 20
echo; echo "## networks"; "$PY" benchmarks/networks.py --reps 3 --paper-reps 1
echo; echo "## train_step"; "$PY" benchmarks/train_step.py --steps 3 --dtypes fp32,fp32_contiguous,bf16
echo; echo "## inference"; "$PY" benchmarks/inference.py --reps 20
