#!/usr/bin/env bash
# The full CPU recipe of RESULTS.md: render a training
# world larger than data_samples/ and held-out test sets (seeds never used for training or
# validation, here or in benchmarks/worlds.py), then train the tutorial preset through the
# three stages with the steps of experiments/full_cpu.json (no class-time plan), and a
# Stereo-only run.
#
#   bash experiments/full_cpu.sh            # 1 h 28 min on a 2-core AVX2 CPU; resumable
#   bash experiments/full_cpu.sh --render-only   # the worlds alone (6.5 min): enough for
#                                                # python experiments/results.py --shipped
#   bash experiments/full_cpu.sh --street [--render-only]   # the street recipe (below)
#
# Output (git-ignored): runs/world/{raw,test_kitti2015,test_odometry}, runs/full/stage{1,2,3},
# runs/stereo_only/stage2. Validation (best-checkpoint choice) uses data_samples/kitti2015 (seed 1);
# the test sets use seeds 201 (KITTI 2015 layout, 200 pairs) and 209, 210 (odometry sequences
# 09, 10). The training drives are seeds 10-13 (data_samples/ uses 0-9, benchmarks/worlds.py
# 101-123). Afterwards: python experiments/results.py (exports the checkpoints, evaluates every
# table row) and bash experiments/ablations.sh.
#
# --street: the same steps on five street worlds (the built-in mix street_varied: the street
# look under five lights, colours, speeds and traffic), 5 drives x 240 frames, seeds 10-14, drive
# d the mix's world d (runs/street/world/raw/worlds.json); validation on 40 pairs of the street
# world of seed 301, test sets of the street world at the seeds above. Output under
# runs/street/ ({world,full,stereo_only}); python experiments/compare_recipes.py then scores it
# beside the shipped models (RESULTS.md, "The street recipe").
set -euo pipefail
street=0 render_only=0
for arg in "$@"; do
    case "$arg" in
        --street) street=1 ;;
        --render-only) render_only=1 ;;
        *) echo "full_cpu.sh: error: unknown argument '$arg' (expected --street, --render-only" \
                "or nothing)" >&2
           exit 2 ;;
    esac
done
cd "$(dirname "$0")/.."
# waiting threads spin only briefly (libgomp), then sleep: a 2-thread run then survives other
# jobs on a 2-core machine (the default long spin made steps 20x slower while anything ran)
export GOMP_SPINCOUNT=${GOMP_SPINCOUNT:-10000}
UDF=${UDF:-.venv/bin/udf}
PY=${PY:-.venv/bin/python}
if [ $street = 1 ]; then
    W=runs/street/world VAL=runs/street/world/val_kitti2015 RUNS=runs/street
else
    W=runs/world VAL=data_samples/kitti2015 RUNS=runs
fi
render() {  # render LAYOUT OUT ARGS... unless OUT/.done exists (so a rerun skips it)
    local layout=$1 out=$2; shift 2
    if [ ! -e "$out/.done-$layout-$*" ]; then
        OMP_NUM_THREADS=1 "$UDF" render "$layout" "$out" --no-progress "$@"
        touch "$out/.done-$layout-$*"
    fi
}
mkdir -p "$W/raw" "$W/test_kitti2015" "$W/test_odometry"
if [ $street = 1 ]; then
    # training set: 5 drives x 240 frames, seeds 10-14, one world of street_varied each;
    # validation and test sets: the street world, seeds 301, 201, 209, 210
    mkdir -p "$VAL"
    ( render raw "$W/raw" --worlds street_varied --drives 5 --seed 10 --count 240 --drive 1 ) &
    ( render kitti2015 "$VAL" --seed 301 --count 40 --world street
      render kitti2015 "$W/test_kitti2015" --seed 201 --count 200 --world street
      render odometry "$W/test_odometry" --seed 209 --count 500 --sequence 9 --world street
      render odometry "$W/test_odometry" --seed 210 --count 500 --sequence 10 --world street ) &
else
    # training world: 4 drives x 300 frames, seeds 10-13; test sets: seeds 201, 209, 210
    ( render raw "$W/raw" --seed 10 --count 300 --drive 1
      render raw "$W/raw" --seed 11 --count 300 --drive 2
      render kitti2015 "$W/test_kitti2015" --seed 201 --count 200
      render odometry "$W/test_odometry" --seed 209 --count 500 --sequence 9 ) &
    ( render raw "$W/raw" --seed 12 --count 300 --drive 3
      render raw "$W/raw" --seed 13 --count 300 --drive 4
      render odometry "$W/test_odometry" --seed 210 --count 500 --sequence 10 ) &
fi
wait
if [ $render_only = 1 ]; then
    echo "full_cpu.sh: rendered $W (--render-only: no training)"
    exit 0
fi
"$PY" experiments/make_configs.py
# the three stages (PWC-only = stage1/best.pt, Ego-motion = stage2/best.pt, Full = stage3/best.pt)
for stage in 1 2 3; do
    "$UDF" train --stage $stage --config experiments/full_cpu.json --data "$W/raw" \
        --val "$VAL" --out "$RUNS/full" --resume --no-progress
done
# Stereo-only (Table 2): stage 2 from the same stage-1 flow with lambda_rig = 0
"$UDF" train --stage 2 --config experiments/stereo_only.json --data "$W/raw" \
    --val "$VAL" --init "$RUNS/full/stage1/best.pt" --out "$RUNS/stereo_only" \
    --resume --no-progress
echo "full_cpu.sh: done"
