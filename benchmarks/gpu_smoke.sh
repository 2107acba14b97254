#!/usr/bin/env bash
# GPU smoke check of CWI's training stack against mjlab's own G1 velocity task (H100 / H200, offline).
#
#   benchmarks/gpu_smoke.sh --quick          # first check: ITERS=20
#   benchmarks/gpu_smoke.sh                  # ITERS=200
#   OUT=/tmp/smoke PARTS="learner cwi" benchmarks/gpu_smoke.sh --quick     # only some parts
#   DEVICE=cpu NUM_ENVS=8 ITERS=2 benchmarks/gpu_smoke.sh                  # CPU dry run
#
# Parts (PARTS, default all, in this order):
#   smi      nvidia-smi summary                                    -> $OUT/nvidia_smi.txt
#   env      benchmarks/env_step.py (Cwi tasks vs Mjlab-Velocity-Flat-Unitree-G1, same run)
#                                                                  -> $OUT/env_step.json
#   learner  benchmarks/learner.py (update alone, samples/s)       -> $OUT/learner.json
#   cwi      cwi train teacher, ITERS iterations at NUM_ENVS       -> $OUT/train_cwi.{log,json}
#   mjlab    mjlab.scripts.train Mjlab-Velocity-Flat-Unitree-G1, the same  -> $OUT/train_mjlab.*
#   study    cwi experiment comparison (CWI, HOVER*, FALCON*, HOMIE*) at STUDY_ITERS iterations and
#            STUDY_NUM_ENVS envs: every baseline's stages on the GPU    -> $OUT/study/
#   learn    (not in the default PARTS; about 10 min on one H100: PARTS=learn) the 16 CMU example
#            clips retargeted to Oli and built into M_u / M_l (or LEARN_DATASET), the teacher
#            trained for LEARN_TEACHER_S s and the student for LEARN_STUDENT_S s at NUM_ENVS
#            (as far as they get: SIGINT saves a last checkpoint), `cwi eval` of the student,
#            its export and both runs' curves                         -> $OUT/learn/
# Each training is timed (wall, startup included) and its log parsed for rsl_rl's per-iteration
# "Collection time" / "Learning time" (mean over the iterations after the first): env-steps/s by
# wall (total steps / wall) and in the loop (steps per iteration / mean iteration time), the
# learner's share learn / (collect + learn), and the peak GPU memory (nvidia-smi memory.used
# sampled every 200 ms, which also counts Warp's allocations). Everything lands under $OUT, with
# $OUT/summary.json and a printed table at the end.
#
# Environment (defaults): OUT=gpu_smoke_out, DEVICE=cuda:0, NUM_ENVS=4096, ITERS=200 (--quick: 20),
# PYTHON=.venv/bin/python (else python3), ENV_STEPS=100 (--quick: 50; env_step.py --steps),
# LEARNER_NUM_ENVS=$NUM_ENVS, LEARNER_REPEATS=3 (--quick: 2), STUDY_ITERS=2, STUDY_NUM_ENVS=1024,
# STUDY_EVAL_EPISODES=64, LEARN_TEACHER_S=330, LEARN_STUDENT_S=150, LEARN_EVAL_EPISODES=1024,
# LEARN_DATASET (a built library; default: built from the CMU example clips), TORCH_THREADS (default 1 on cpu; there
# also OMP_NUM_THREADS, for the trainings).
set -euo pipefail

QUICK=0
for arg in "$@"; do
  case "$arg" in
    --quick) QUICK=1 ;;
    -h | --help)
      sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'
      exit 0
      ;;
    *)
      echo "unknown argument: $arg (see --help)" >&2
      exit 2
      ;;
  esac
done

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
if [[ -z "${PYTHON:-}" ]]; then
  if [[ -x .venv/bin/python ]]; then PYTHON=.venv/bin/python; else PYTHON=python3; fi
fi
DEVICE="${DEVICE:-cuda:0}"
NUM_ENVS="${NUM_ENVS:-4096}"
if ((QUICK)); then
  ITERS="${ITERS:-20}" ENV_STEPS="${ENV_STEPS:-50}" LEARNER_REPEATS="${LEARNER_REPEATS:-2}"
else
  ITERS="${ITERS:-200}" ENV_STEPS="${ENV_STEPS:-100}" LEARNER_REPEATS="${LEARNER_REPEATS:-3}"
fi
LEARNER_NUM_ENVS="${LEARNER_NUM_ENVS:-$NUM_ENVS}"
PARTS="${PARTS:-smi env learner cwi mjlab study}"
STUDY_ITERS="${STUDY_ITERS:-2}"
STUDY_NUM_ENVS="${STUDY_NUM_ENVS:-1024}"
STUDY_EVAL_EPISODES="${STUDY_EVAL_EPISODES:-64}"
LEARN_TEACHER_S="${LEARN_TEACHER_S:-330}"
LEARN_STUDENT_S="${LEARN_STUDENT_S:-150}"
LEARN_EVAL_EPISODES="${LEARN_EVAL_EPISODES:-1024}"
LEARN_DATASET="${LEARN_DATASET:-}"
OUT="${OUT:-gpu_smoke_out}"
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
export PYTHONUNBUFFERED=1 PYTHONWARNINGS="ignore::FutureWarning"

THREADS=()
if [[ -n "${TORCH_THREADS:-}" ]]; then
  THREADS=(--torch-threads "$TORCH_THREADS")
elif [[ "$DEVICE" == cpu ]]; then
  THREADS=(--torch-threads 1)
fi
if [[ "$DEVICE" == cpu ]]; then
  # The trainings take no thread flag; torch reads OMP_NUM_THREADS (1: steadier on a small CPU).
  export OMP_NUM_THREADS="${TORCH_THREADS:-${OMP_NUM_THREADS:-1}}"
fi
if [[ "$DEVICE" == cpu ]]; then
  GPU_IDS=(--gpu-ids None)
  GPU_INDEX=""
else
  GPU_INDEX="${DEVICE#cuda:}"
  [[ "$GPU_INDEX" == "$DEVICE" ]] && GPU_INDEX=0
  GPU_IDS=(--gpu-ids "$GPU_INDEX")
fi

want() { [[ " $PARTS " == *" $1 "* ]]; }
say() { printf '\n=== %s\n' "$*"; }

SAMPLER_PID=""
stop_sampler() {
  if [[ -n "$SAMPLER_PID" ]]; then
    kill "$SAMPLER_PID" 2>/dev/null || true
    wait "$SAMPLER_PID" 2>/dev/null || true
    SAMPLER_PID=""
  fi
}
trap stop_sampler EXIT

start_sampler() { # $1: file of memory.used samples (MiB); nothing without a GPU
  : >"$1"
  if [[ -n "$GPU_INDEX" ]] && command -v nvidia-smi >/dev/null; then
    nvidia-smi -i "$GPU_INDEX" --query-gpu=memory.used --format=csv,noheader,nounits -lms 200 \
      >"$1" 2>/dev/null &
    SAMPLER_PID=$!
  fi
}

now() { date +%s.%N; }

# timed_train NAME CMD...: run a training, tee its output, sample GPU memory, parse the log.
timed_train() {
  local name="$1"
  shift
  local log="$OUT/train_$name.log" mem="$OUT/train_$name.mem" start end rc=0
  say "train $name: $*"
  start_sampler "$mem"
  start=$(now)
  "$@" 2>&1 | tee "$log" || rc=$?
  end=$(now)
  stop_sampler
  if ((rc != 0)); then
    echo "train $name failed (exit $rc); see $log" >&2
    return "$rc"
  fi
  "$PYTHON" - "$name" "$log" "$mem" "$start" "$end" "$NUM_ENVS" "$ITERS" "$DEVICE" \
    "$OUT/train_$name.json" <<'PY'
import json, re, statistics, sys

name, log, mem, start, end, num_envs, iters, device, out = sys.argv[1:]
text = re.sub(r"\x1b\[[0-9;]*m", "", open(log, errors="replace").read())
collect = [float(x) for x in re.findall(r"Collection time:\s*([0-9.]+)s", text)]
learn = [float(x) for x in re.findall(r"Learning time:\s*([0-9.]+)s", text)]
totals = [int(x) for x in re.findall(r"Total steps:\s*(\d+)", text)]
wall = float(end) - float(start)
n = min(len(collect), len(learn))
if n == 0 or not totals:
  sys.exit(f"{log}: no 'Collection time' / 'Learning time' / 'Total steps' lines found")
steady = slice(1, n) if n > 1 else slice(0, n)  # the first iteration pays one-off compilation
c, l = statistics.fmean(collect[steady]), statistics.fmean(learn[steady])
per_iter = totals[-1] / len(totals)
samples = [int(s) for s in open(mem).read().split() if s.strip().isdigit()]
r = {
  "name": name,
  "device": device,
  "num_envs": int(num_envs),
  "iterations": n,
  "iterations_requested": int(iters),
  "total_env_steps": totals[-1],
  "wall_s": wall,
  "env_steps_per_s_wall": totals[-1] / wall,
  "env_steps_per_s_loop": per_iter / (c + l),
  "collect_s": c,
  "learn_s": l,
  "learn_share": l / (c + l),
  "peak_gpu_mem_mib": max(samples) if samples else None,
}
open(out, "w").write(json.dumps(r, indent=2))
print(
  f"{name}: {n} it, wall {wall:.1f} s, {r['env_steps_per_s_wall']:,.0f} env-steps/s (wall), "
  f"{r['env_steps_per_s_loop']:,.0f} (loop), collect {c:.3f} s, learn {l:.3f} s per iteration, "
  f"learn share {100 * r['learn_share']:.1f} %, peak GPU mem {r['peak_gpu_mem_mib']} MiB"
)
PY
}

say "gpu_smoke: DEVICE=$DEVICE NUM_ENVS=$NUM_ENVS ITERS=$ITERS PYTHON=$PYTHON OUT=$OUT"
say "parts: $PARTS"

if want smi; then
  say "nvidia-smi"
  if command -v nvidia-smi >/dev/null; then
    {
      nvidia-smi --format=csv \
        --query-gpu=index,name,driver_version,memory.total,memory.used,utilization.gpu,mig.mode.current
      nvidia-smi
    } | tee "$OUT/nvidia_smi.txt"
  else
    echo "nvidia-smi not found (no GPU here)" | tee "$OUT/nvidia_smi.txt"
  fi
  "$PYTHON" -c 'import torch, sys; print("torch", torch.__version__, "cuda", torch.version.cuda,
    "available", torch.cuda.is_available(),
    torch.cuda.get_device_name(0) if torch.cuda.is_available() else "")' | tee -a "$OUT/nvidia_smi.txt"
fi

if want env; then
  say "env_step.py"
  "$PYTHON" benchmarks/env_step.py --device "$DEVICE" --num-envs "$NUM_ENVS" --steps "$ENV_STEPS" \
    "${THREADS[@]}" --out "$OUT/env_step.json" 2>&1 | tee "$OUT/env_step.log"
fi

if want learner; then
  say "learner.py"
  "$PYTHON" benchmarks/learner.py --device "$DEVICE" --num-envs "$LEARNER_NUM_ENVS" \
    --repeats "$LEARNER_REPEATS" "${THREADS[@]}" --out "$OUT/learner.json" 2>&1 \
    | tee "$OUT/learner.log"
fi

if want cwi; then
  timed_train cwi "$PYTHON" -m cwi.cli train teacher --device "$DEVICE" --num-envs "$NUM_ENVS" \
    --max-iterations "$ITERS" --log-root "$OUT/logs/cwi"
fi

if want mjlab; then
  timed_train mjlab "$PYTHON" -m mjlab.scripts.train Mjlab-Velocity-Flat-Unitree-G1 \
    --env.scene.num-envs "$NUM_ENVS" --agent.max-iterations "$ITERS" --agent.logger tensorboard \
    --log-root "$OUT/logs/mjlab" "${GPU_IDS[@]}"
fi

if want study; then
  say "cwi experiment comparison: $STUDY_ITERS iterations x $STUDY_NUM_ENVS envs"
  "$PYTHON" -m cwi.cli experiment comparison --iterations "$STUDY_ITERS" \
    --num-envs "$STUDY_NUM_ENVS" --device "$DEVICE" --eval-episodes "$STUDY_EVAL_EPISODES" --eval-episode-s 5 \
    --out "$OUT/study" 2>&1 | tee "$OUT/study.log" | grep -E '^\[experiment\]|not run' || true
fi

# within SECONDS CMD...: run CMD, interrupted (SIGINT, as Ctrl-C) after SECONDS; cwi train then saves
# a last checkpoint and exits 130. Running out of time is the plan here, not a failure.
within() {
  local seconds="$1" rc=0
  shift
  timeout -s INT -k 120 "$seconds" "$@" || rc=$?
  if ((rc == 124 || rc == 130)); then return 0; fi
  return "$rc"
}

# checkpoint_of RUN_ROOT: the checkpoint in the newest summary.json under RUN_ROOT.
checkpoint_of() {
  "$PYTHON" - "$1" <<'PY'
import json, sys
from pathlib import Path

summaries = sorted(Path(sys.argv[1]).rglob("summary.json"), key=lambda p: p.stat().st_mtime)
if not summaries:
  sys.exit(f"{sys.argv[1]}: no run summary.json (did the training start?)")
print(json.loads(summaries[-1].read_text())["checkpoint"])
PY
}

if want learn; then
  L="$OUT/learn"
  mkdir -p "$L"
  if [[ -z "$LEARN_DATASET" ]]; then
    say "learn: the CMU example clips -> Oli clips -> M_u / M_l library"
    clips="$("$PYTHON" -m cwi.examples)"
    "$PYTHON" -m cwi.cli retarget "$clips" --robot oli --out "$L/clips" --workers "$(nproc)" --quiet
    for kind in walk squat; do
      "$PYTHON" -m cwi.cli dataset propose "$L/clips" --kind "$kind" --out "$L/$kind.yaml"
    done
    "$PYTHON" -m cwi.cli dataset build "$L/clips" --robot oli --out "$L/dataset" \
      --walk "$L/walk.yaml" --squat "$L/squat.yaml"
    LEARN_DATASET="$L/dataset"
  fi
  timed_train learn_teacher within "$LEARN_TEACHER_S" "$PYTHON" -m cwi.cli train teacher \
    --robot oli --dataset "$LEARN_DATASET" --device "$DEVICE" --num-envs "$NUM_ENVS" \
    --max-iterations 100000 --save-interval 25 --log-root "$L/teacher"
  teacher="$(checkpoint_of "$L/teacher")"
  timed_train learn_student within "$LEARN_STUDENT_S" "$PYTHON" -m cwi.cli train student \
    --robot oli --dataset "$LEARN_DATASET" --teacher "$teacher" --device "$DEVICE" \
    --num-envs "$NUM_ENVS" --max-iterations 100000 --save-interval 25 --log-root "$L/student"
  student="$(checkpoint_of "$L/student")"
  say "learn: eval, export, curves of $student"
  "$PYTHON" -m cwi.cli eval --checkpoint "$student" --dataset "$LEARN_DATASET" --device "$DEVICE" \
    --episodes "$LEARN_EVAL_EPISODES" --out "$L/eval.json" 2>&1 | tee "$L/eval.log"
  "$PYTHON" -m cwi.cli export --checkpoint "$student" --dataset "$LEARN_DATASET" --out "$L/export"
  for stage in teacher student; do
    run_dir="$(dirname "$(checkpoint_of "$L/$stage")")"
    "$PYTHON" -m cwi.cli plot "$run_dir" --out "$L/curves_$stage.png"
  done
fi

say "summary"
"$PYTHON" - "$OUT" <<'PY'
import json, sys
from pathlib import Path

out = Path(sys.argv[1])
def load(name):
  p = out / name
  return json.loads(p.read_text()) if p.is_file() else None

trainings = ("train_cwi", "train_mjlab", "train_learn_teacher", "train_learn_student")
summary = {k: load(f"{k}.json") for k in ("env_step", "learner", *trainings)}
summary["study"] = load("study/experiment.json")
summary["learn_eval"] = load("learn/eval.json")
(out / "summary.json").write_text(json.dumps(summary, indent=2))
env = summary["env_step"]
if env:
  base = env["baseline"]
  print(f"env_step ({env['num_envs']} envs, {env['device']}): baseline "
        f"{base['env_steps_per_s']:,.0f} env-steps/s (drift {100 * base['drift']:+.1f} %)")
  for t in env["tasks"]:
    print(f"  {t['task']:30} {t['env_steps_per_s']:>12,.0f} env-steps/s  ratio {t['cost_ratio']:.2f}")
lrn = summary["learner"]
if lrn:
  print(f"learner ({lrn['num_envs']} x {lrn['num_steps_per_env']}, {lrn['device']}):")
  for r in lrn["configs"]:
    print(f"  {r['config']:8} {r['s_per_update']:.3f} s/update  {r['samples_per_s']:>12,.0f} samples/s"
          f"  ppo {r['ppo_s']:.3f} s  amp {r['amp_s']:.3f} s")
for key in trainings:
  r = summary[key]
  if r:
    mem = f"{r['peak_gpu_mem_mib']} MiB" if r["peak_gpu_mem_mib"] is not None else "n/a"
    print(f"{key:20} {r['iterations']:>4} it  wall {r['wall_s']:7.1f} s  "
          f"{r['env_steps_per_s_wall']:>10,.0f} env-steps/s (wall)  "
          f"{r['env_steps_per_s_loop']:>10,.0f} (loop)  learn share {100 * r['learn_share']:5.1f} %"
          f"  peak mem {mem}")
study = summary["study"]
if study:
  print(f"study: evaluated {study['evaluated']}, failed {list(study['failed'])}")
learned = summary["learn_eval"]
if learned:
  m, ci = learned["metrics"], learned["metrics_ci95"]
  print("learn: student " + ", ".join(
    f"{k} {m[k]:.4g}" + (f" [{ci[k][0]:.4g}, {ci[k][1]:.4g}]" if ci.get(k) else "")
    for k in ("SR", "p_ee_mm", "v_err", "h_err_mm") if m.get(k) is not None))
print(f"wrote {out / 'summary.json'}")
PY
