#!/usr/bin/env bash
# Measured analyses behind RESULTS.md's claim-by-claim section (after full_cpu.sh and results.py).
#
#   bash experiments/ablations.sh                  # about 2 h on 2 idle CPU cores; resumable
#   bash experiments/ablations.sh --analyses-only  # evaluation only (items 2, 3, 7-9 on the
#                                                  # recipe's checkpoints)
#
# 1. claim 3: PWC-only trained further on stage 3's exact schedule with the stage-1 loss alone
#    (is the Full model's better flow due to stage 3's losses or to 1200 more steps?);
# 2. claims 1-2: the rigid flow's error split into its depth and pose parts (ground truth swapped
#    in for each), for the Ego-motion (stage 2) and Full (stage 3) checkpoints;
# 3. claim 5: the moving pixels inside region R with the optical flow and with the true flow,
#    for the paper's region rule and for the lever (ranked by distance over depth);
# 4. claim 4: stage 2 with the paper's ungated rigid term from the same stage-1 checkpoint (the
#    recipe gates its depth gradient: options.rigid_depth_gate = true);
# 5. claim 6: stage 3 from the recipe's stage-2 checkpoint with the moving region's own
#    photometric term (experiments/moving.json, options.lambda_move = 1);
# 6. stage 3 from that ungated stage 2, ungated too (the paper's stages 2 and 3);
# 7. claims 2, 4 and 5: the rigid alignment choosing its region 3 times (alignment.iterations = 3),
#    on the recipe's stage-2 checkpoint (evaluation only) and in a stage 3 trained with it
#    (experiments/align_iter.json), with experiments/depth_bias.py's signed errors;
# 8. claim 2: the aligned stage-2 pose against MotionNet's, parts swapped (experiments/ate_decomposition.py);
# 9. claims 2 and 5: region R ranked by distance / depth (alignment.selection "relative") on the
#    shipped stage-2 and Full checkpoints: what the claim-5 lever does to the pose;
# 10. claims 2-4: stage 3 with stage 1's loss on the backward flow too (options.stage3_flow_backward,
#    experiments/flow_backward.json);
# 11. the real-frame target: stage 3 with a census term on the flow's and the stereo
#    reconstructions (experiments/census.json), and benchmarks/real_frames.py on the folder of
#    real frames named by REAL_FRAMES_DIR, where it is set (those frames never enter the
#    repository: KITTI's licence);
# 12. the run-to-run spread: the recipe's own stage 3 again with seeds 1 and 2
#    (data order and augmentation), from the same stage-2 checkpoint: how far one run's figures
#    and each claim's margin can move without any change of method;
# and, for Table 2, experiments/disparity_gap.py on the Full checkpoint.
set -euo pipefail
case "${1:-}" in
    ""|--analyses-only) ;;
    *) echo "ablations.sh: error: unknown argument '$1' (expected nothing or --analyses-only)" >&2
       exit 2 ;;
esac
cd "$(dirname "$0")/.."
export GOMP_SPINCOUNT=${GOMP_SPINCOUNT:-10000}
UDF=${UDF:-.venv/bin/udf}
PY=${PY:-.venv/bin/python}
TEST=runs/world/test_kitti2015
mkdir -p runs/results

# train STAGE CONFIG OUT [ARGS]: a stage of experiments/CONFIG.json on the training world
train() {
    local stage=$1 config=$2 out=$3
    shift 3
    "$UDF" train --stage "$stage" --config "experiments/$config.json" --data runs/world/raw \
        --val data_samples/kitti2015 --out "$out" --resume --no-progress "$@"
}
# kitti NAME CHECKPOINT [ARGS]: runs/results/kitti_NAME.json on the test set, unless it exists
kitti() {
    local name=$1 ckpt=$2
    shift 2
    [ -e "runs/results/kitti_$name.json" ] || "$UDF" evaluate --data "$TEST" \
        --checkpoint "$ckpt" "$@" --no-progress --json "runs/results/kitti_$name.json"
}
# odometry NAME CHECKPOINT [ARGS]: runs/results/odometry_SS_NAME.json of sequences 09 and 10
odometry() {
    local name=$1 ckpt=$2 seq
    shift 2
    for seq in 09 10; do
        [ -e "runs/results/odometry_${seq}_$name.json" ] || "$UDF" evaluate --layout odometry \
            --data runs/world/test_odometry --sequence "$seq" --checkpoint "$ckpt" "$@" \
            --no-progress --json "runs/results/odometry_${seq}_$name.json"
    done
}
# the analyses first (evaluation only, minutes), then the trainings (4, 5, 6, 1 above); each step
# is skipped when its result exists, so a second run resumes where the first stopped
for s in 2 3; do
    [ -e runs/results/decomposition_stage$s.json ] || "$PY" experiments/rigid_flow_decomposition.py \
        --checkpoint data_samples/checkpoints/stage$s.pt --pwc data_samples/checkpoints/stage1.pt \
        --data "$TEST" --json runs/results/decomposition_stage$s.json \
        | tee runs/results/decomposition_stage$s.md
done
# 3. claim 5: moving pixels inside region R, with the model's optical flow and with the true flow
for sel in paper relative; do
    name=region_r_stage3$([ $sel = paper ] || echo _$sel)
    [ -e runs/results/$name.json ] || "$PY" experiments/region_r.py \
        --checkpoint data_samples/checkpoints/stage3.pt --data "$TEST" --selection $sel \
        --json runs/results/$name.json | tee runs/results/$name.md
done
# Table 2: where the Full disparity loses to SGBM (D1 by true disparity), and whether l_st prefers
# the truth to the model's disparity
[ -e runs/results/disparity_gap_stage3.json ] || "$PY" experiments/disparity_gap.py \
    --checkpoint data_samples/checkpoints/stage3.pt --data "$TEST" \
    --json runs/results/disparity_gap_stage3.json | tee runs/results/disparity_gap_stage3.md
# 7. claims 2 and 5: the region chosen 3 times on the recipe's stage-2 and Full checkpoints
#    (evaluation)
kitti stage2_iter runs/full/stage2/best.pt --align-iterations 3
odometry stage2_iter runs/full/stage2/best.pt --align-iterations 3
kitti stage3_iter runs/full/stage3/best.pt --align-iterations 3
odometry stage3_iter runs/full/stage3/best.pt --align-iterations 3
# claim 4: the depth's signed error by distance, Stereo-only -> Ego-motion -> Full
[ -e runs/results/depth_bias.json ] || "$PY" experiments/depth_bias.py \
    --checkpoint runs/stereo_only/stage2/best.pt --checkpoint runs/full/stage2/best.pt \
    --checkpoint runs/full/stage3/best.pt \
    --data "$TEST" --json runs/results/depth_bias.json | tee runs/results/depth_bias.md
# 8. claim 2: which part of the aligned stage-2 pose raises the 5-frame ATE (parts swapped)
for seq in 09 10; do
    [ -e runs/results/ate_decomposition_stage2_$seq.json ] || {
        "$UDF" predict --layout odometry --data runs/world/test_odometry --sequence $seq \
            --checkpoint runs/full/stage2/best.pt --no-progress --out runs/odo_pred/stage2_$seq
        "$PY" experiments/ate_decomposition.py --data runs/world/test_odometry --sequence $seq \
            --ego runs/odo_pred/stage2_$seq/rigid_ego/$seq.txt \
            --align runs/odo_pred/stage2_$seq/rigid_align/$seq.txt \
            --json runs/results/ate_decomposition_stage2_$seq.json \
            | tee runs/results/ate_decomposition_stage2_$seq.md
    }
done
# 9. claims 2 and 5: region R ranked by distance / depth, evaluation only (its region share is
#    item 3's)
for s in 2 3; do
    kitti stage${s}_relative data_samples/checkpoints/stage$s.pt --align-selection relative
    odometry stage${s}_relative data_samples/checkpoints/stage$s.pt --align-selection relative
done
[ "${1:-}" = --analyses-only ] && { echo "ablations.sh: analyses done"; exit 0; }
# 4. claim 4: the paper's ungated rigid term in stage 2
train 2 ungated runs/ungated --init runs/full/stage1/best.pt
kitti ungated runs/ungated/stage2/best.pt
odometry ungated runs/ungated/stage2/best.pt
# 5. claim 6: the moving region's own photometric term in stage 3
train 3 moving runs/moving --init runs/full/stage2/best.pt
kitti moving runs/moving/stage3/best.pt
# 6. claims 1, 2 and 4 without the gate in any stage: stage 3 from the ungated stage 2 (the
#    paper's stages 2 and 3 from the recipe's stage-1 flow)
train 3 ungated runs/ungated
# its last step: it never beat its start on validation, so its best.pt is the ungated stage 2
kitti ungated_full runs/ungated/stage3/last.pt
odometry ungated_full runs/ungated/stage3/last.pt
# 1. claim 3: PWC-only trained further with the stage-1 loss alone
train 1 pwc_longer runs/pwc_longer --init runs/full/stage1/best.pt
kitti pwc_longer runs/pwc_longer/stage1/best.pt
# 7. claims 2, 4 and 5: stage 3 trained with the region chosen 3 times
train 3 align_iter runs/align_iter --init runs/full/stage2/best.pt
kitti align_iter runs/align_iter/stage3/best.pt
odometry align_iter runs/align_iter/stage3/best.pt
[ -e runs/results/region_r_align_iter.json ] || "$PY" experiments/region_r.py \
    --checkpoint runs/align_iter/stage3/best.pt --data "$TEST" \
    --json runs/results/region_r_align_iter.json | tee runs/results/region_r_align_iter.md
[ -e runs/results/depth_bias_align_iter.json ] || "$PY" experiments/depth_bias.py \
    --checkpoint runs/align_iter/stage3/best.pt \
    --data "$TEST" --json runs/results/depth_bias_align_iter.json \
    | tee runs/results/depth_bias_align_iter.md
# 10. claims 2-4: stage 3 with stage 1's loss on the backward flow as well
train 3 flow_backward runs/flow_backward --init runs/full/stage2/best.pt
kitti flow_backward runs/flow_backward/stage3/best.pt
odometry flow_backward runs/flow_backward/stage3/best.pt
# 11. the real-frame target: stage 3 with census terms on the flow and the stereo
train 3 census runs/census --init runs/full/stage2/best.pt
kitti census runs/census/stage3/best.pt
odometry census runs/census/stage3/best.pt
if [ -n "${REAL_FRAMES_DIR:-}" ] && [ -d "$REAL_FRAMES_DIR" ] \
        && [ ! -e runs/results/real_frames_census.md ]; then
    "$PY" benchmarks/real_frames.py "$REAL_FRAMES_DIR" --checkpoint data_samples/checkpoints/stage3.pt \
        --checkpoint runs/census/stage3/best.pt --breakdown > runs/results/real_frames_census.md.part \
        && mv runs/results/real_frames_census.md.part runs/results/real_frames_census.md
fi
# 12. the run-to-run spread: the recipe's stage 3 with seeds 1 and 2
for seed in 1 2; do
    train 3 full_cpu runs/full_seed$seed --init runs/full/stage2/best.pt --seed $seed
    kitti seed$seed runs/full_seed$seed/stage3/best.pt
    odometry seed$seed runs/full_seed$seed/stage3/best.pt
done
echo "ablations.sh: done"
