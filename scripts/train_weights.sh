#!/usr/bin/env bash
# Train a prior and a detector from scratch on one procedural object library, resumably: the recipe of the
# shipped weights (weights_spec/*.yaml) as one script. Every step skips what is already complete and the two
# training steps resume from their checkpoints, so the script can be stopped and run again at any time.
#
#   scripts/train_weights.sh [LIBRARY] [ROOT]          # LIBRARY classic | wide (default wide), ROOT default runs/LIBRARY
#
# Writes ROOT/data/{train/sSEED,val,test} (shapo synth), ROOT/prior.pt (shapo fit-prior), ROOT/detector/ (shapo train,
# the best validation epoch in ROOT/detector/detector.pt) and ROOT/steps.log (each command with its start and end).
# On 2 quiet CPU cores: prior ~25 min, data ~15 min, detector ~2 h for 40 epochs (torchrun, 2 processes x 1 thread).
# NICE (default 10) is the scheduling priority of every step; THREADS (default 1) torch threads per process.
# The detector step reads DET (run folder, default ROOT/detector), EPOCHS (40), BUDGET (minutes, 240), LR (the preset's
# when empty) and INIT (detector weights to start from, e.g. the shipped detector for a fine-tune; empty: from scratch).
set -euo pipefail
LIBRARY=${1:-wide}
ROOT=${2:-runs/$LIBRARY}
NICE=${NICE:-10}
THREADS=${THREADS:-1}
SHAPO=${SHAPO:-$(command -v shapo || echo .venv/bin/shapo)}
PY=${PY:-$(dirname "$SHAPO")/python}
mkdir -p "$ROOT/data/train"
LOG="$ROOT/steps.log"

step() {  # step NAME DONE_PATH COMMAND...: run COMMAND unless DONE_PATH exists
  local name=$1 done=$2
  shift 2
  if [ -e "$done" ]; then
    echo "$(date -u +%FT%TZ) skip $name ($done exists)" | tee -a "$LOG"
    return
  fi
  echo "$(date -u +%FT%TZ) start $name: $*" | tee -a "$LOG"
  nice -n "$NICE" "$@"
  echo "$(date -u +%FT%TZ) done $name" | tee -a "$LOG"
}

# fit-prior resumes from ROOT/prior.pt's checkpoint by itself; the finished database is the done marker
step "prior" "$ROOT/prior.pt" \
  "$SHAPO" fit-prior --synth 50 --held-out 3 --library "$LIBRARY" --out "$ROOT/prior.pt" --threads "$THREADS"


SYNTH=(--instances-per-category 16 --depth-noise kinect --library "$LIBRARY" -j 1 --no-contact-sheet)
for seed in 11 14 15 16; do
  step "train chunk s$seed" "$ROOT/data/train/s$seed" \
    "$SHAPO" synth --out "$ROOT/data/train/s$seed" --split train --frames 800 --seed "$seed" "${SYNTH[@]}"
done
step "val split" "$ROOT/data/val" "$SHAPO" synth --out "$ROOT/data/val" --split val --frames 120 --seed 12 "${SYNTH[@]}"
step "test split" "$ROOT/data/test" "$SHAPO" synth --out "$ROOT/data/test" --split test --frames 240 --seed 13 "${SYNTH[@]}"


DET=${DET:-$ROOT/detector}
EXTRA=()
if [ -e "$DET/checkpoints/last.pt" ]; then
  EXTRA=(--resume)  # a run that saved a checkpoint: its config.yaml and position, so INIT is not read again
elif [ -n "${INIT:-}" ]; then
  EXTRA=(--init "$INIT")
fi
[ -n "${LR:-}" ] && EXTRA+=(--lr "$LR")
step "detector" "$DET/detector.pt" \
  "$PY" -m torch.distributed.run --standalone --nproc_per_node 2 "$SHAPO" train --data "$ROOT/data/train" \
  --val "$ROOT/data/val" --prior "$ROOT/prior.pt" --out "$DET" --epochs "${EPOCHS:-40}" \
  --time-budget "${BUDGET:-240}" --threads "$THREADS" "${EXTRA[@]}"
echo "$(date -u +%FT%TZ) all steps complete: $ROOT/prior.pt, $DET/detector.pt" | tee -a "$LOG"
