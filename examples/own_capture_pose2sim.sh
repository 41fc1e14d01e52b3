#!/usr/bin/env bash
# A real capture of your own, step by step, on the Pose2Sim demo: 4 portrait HD cameras, a Qualisys
# calibration, OpenPose BODY_25B detections in another folder, no clean plate.
#
#   bash examples/own_capture_pose2sim.sh [DEMO_DIR] [OUT_DIR] [FRAMES]
#
# DEMO_DIR defaults to ../shared/pose2sim-demo, OUT_DIR to pose2sim-out, FRAMES (START:STOP[:STEP]
# of the take) to all 100 frames. Your own take works the same way: a folder with videos/ (or
# images/) and a calibration (calibration.toml, a .qca.txt or intri.yml + extri.yml), and your
# detections' folder (docs/capture.md, docs/calibration.md, docs/labels.md).
set -euo pipefail
DEMO=${1:-../shared/pose2sim-demo}
OUT=${2:-pose2sim-out}
FRAMES=${3:-0:100}
CAPTURE="$DEMO/Demo_SinglePerson"
POSE="$DEMO/S00_Demo_Session/S00_P00_SingleParticipant/S00_P00_T01_BalancingTrial/pose"
mkdir -p "$OUT"

# 1. what semvol sees: cameras, frame sizes, frames, fps and the calibration it found
semvol inspect "$CAPTURE"

# 2. import the OpenPose detections onto the 26 joints (the nearest, most complete person per view)
semvol label "$CAPTURE" --keypoints "$POSE" -o "$OUT/openpose.zarr" --frames "$FRAMES" --overwrite

# 3. the baseline a Pose2Sim user has: their triangulation from all 4 cameras
semvol triangulate "$CAPTURE" --labels "$OUT/openpose.zarr" -o "$OUT/triangulated_4views.csv" --overwrite
#    ... and as Pose2Sim finishes it: short gaps filled, Butterworth-filtered (6 Hz), a TRC with the marker
#    names of Pose2Sim's BODY_25B OpenSim setup (straight from the detection files: no frames needed)
semvol triangulate "$CAPTURE" --keypoints "$POSE" --frames "$FRAMES" --fill-gaps 10 --filter butterworth \
    --markers body25b -o "$OUT/triangulated_4views_filtered.trc" --overwrite

# 4. semvol from 2 neighbouring cameras, its joints fused with the same detections of those 2 views
#    (without --labels it would use the built-in cpm, trained on synthetic renders and far off on
#    this footage: docs/results_real.md; infer says so when the views' detections disagree)
semvol infer "$CAPTURE" --cams 2 --labels "$OUT/openpose.zarr" --frames "$FRAMES" -o "$OUT/result.zarr" \
    --overwrite

# 5. the joints for OpenSim (TRC, Y up) and as CONTRACT §3 CSV, and the refined volume as meshes
semvol export-joints "$OUT/result.zarr" -o "$OUT/joints.trc" --format trc --overwrite
semvol export-joints "$OUT/result.zarr" -o "$OUT/joints.csv" --overwrite
semvol export-mesh "$OUT/result.zarr" -o "$OUT/meshes" --format obj --overwrite

# 6. how good is it, without 3D ground truth: the reprojection error in the 2 cameras infer did not
#    see, against triangulating the 2 it saw, and the distance to the 4-view triangulation
semvol evaluate-2d "$OUT/result.zarr" --labels "$OUT/openpose.zarr" -o "$OUT/evaluate_2d" --overwrite
echo "wrote $OUT: openpose.zarr, triangulated_4views.csv, triangulated_4views_filtered.trc, result.zarr, joints.trc, joints.csv, meshes/, evaluate_2d/"
