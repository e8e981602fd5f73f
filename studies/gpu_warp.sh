#!/usr/bin/env bash
# Issue 25's GPU figures: MuJoCo Warp against MJX's JAX physics, bare and in the closed loop.
#
# warp-lang's wheel (150 MB) is larger than one device call carries, so it travels in two
# calls (studies/README.md, "MuJoCo Warp"): call 1 carries .whl/a (the first 60 MiB of
# warp.so.xz) and copies it to /tmp/parts; call 2, at once (the machine stays warm 30 s),
# carries .whl/b (the rest, warp-clang.so.xz, the other Python files of warp-lang and the
# mujoco wheels) and runs this script:
#   call 1: mkdir -p /tmp/parts && cp .whl/a/* /tmp/parts/
#   call 2: bash studies/gpu_warp.sh [stage ...]     (default: bare loop)
# Stages that run MJX's JAX physics only (robust, joint, amcost, tune, determinism) need no
# warp-lang: one call carrying .whl/c (the mujoco wheels and the pure-Python packages the
# image lacks) with NO_WARP=1 installs those alone.
# Logs go to $OUT (or ./gpu_out).
set -u
OUT=${OUT:-gpu_out}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
S=/tmp/site; B=.whl/b
if [ -n "${NO_WARP:-}" ]; then
  [ -d $S/mujoco ] || python3 -m pip install -q --no-index --no-deps --no-compile \
    --no-cache-dir --upgrade --target $S .whl/c/*.whl || exit 3
elif [ ! -f $S/warp/bin/warp.so ]; then
  mkdir -p $S
  cat /tmp/parts/warp.so.xz.aa $B/warp.so.xz.ab > /tmp/w.xz || exit 3
  echo "$(cat $B/warp.so.xz.sha256)  /tmp/w.xz" | sha256sum -c || exit 3
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target $S $B/*.whl || exit 3
  tar -xJf $B/warp_rest.tar.xz -C $S || exit 3
  python3 - <<EOF || exit 3
import lzma, shutil
for a, b in (("/tmp/w.xz", "$S/warp/bin/warp.so"), ("$B/warp-clang.so.xz", "$S/warp/bin/warp-clang.so")):
    with lzma.open(a) as f, open(b, "wb") as g:
        shutil.copyfileobj(f, g)
EOF
fi
export PYTHONPATH=$S:.
log() { echo "== $(date +%T) $*" | tee -a "$OUT/log.txt"; }
run() { local t=$1; shift; log "$*"; timeout "$t" "$@" 2>&1 | grep -v "^Module " | tee -a "$OUT/log.txt"; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a "$OUT/log.txt"
stages=("$@"); [ ${#stages[@]} -eq 0 ] && stages=(bare loop)
for stage in "${stages[@]}"; do
  case $stage in
  bare)  # bare physics at 4,096-262,144 worlds, both backends in one process; agreement
    run ${T_BARE:-160} python3 studies/bench_warp.py --batches 4096 16384 65536 262144 \
        --steps 40 --repeats 1 --agree-steps 250 --json "$OUT/bare.json" ;;
  loop)  # the closed loop on each backend (compile times too)
    run ${T_LOOP:-140} python3 -m capjax bench --plant mjx --physics warp jax --batches 65536 \
        --duration 0.25 --repeats 1 ;;
  sweep)  # a fresh 10,000-push sweep on each backend
    # shellcheck disable=SC2086
    run ${T_SWEEP:-200} python3 -m capjax bench --plant all --physics jax warp --batches ${SWEEP_BATCHES:-16384 65536} \
        --duration 0.25 --repeats 1 --sweep-cells 10000 --no-progress ;;
  default)  # the default study as a user runs it (physics "auto": Warp here), then on JAX
    run ${T_DEFAULT:-150} python3 -m capjax sweep --out "$OUT/default_auto" --no-plots --no-progress
    [ -n "${DEFAULT_JAX:-}" ] && run ${T_DEFAULT:-150} python3 -m capjax sweep --out "$OUT/default_jax" \
        --no-plots --no-progress --set simulation.physics=jax ;;
  robust)  # issue 24's GPU study in one process (its model and sensing errors as one design:
    # six concurrent processes were slower, 45-54 s a bisection step each instead of 5 s:
    # the GPU runs one process's kernels at a time)
    run ${T_ROBUST:-590} python3 studies/robustness.py --gpu --out "$OUT/robustness" ${ROBUST_ONLY:+--only $ROBUST_ONLY} ;;
  joint)  # issue 24's joint Sobol study at GPU size
    run ${T_JOINT:-500} python3 studies/robustness.py --joint --gpu --num 1024 --out "$OUT/joint" ;;
  amcost)  # issue 18: what the realised angular momentum costs the loop, bare MJX beside it
    # shellcheck disable=SC2086
    run ${T_AMCOST:-400} python3 studies/bench_am_cost.py --batches ${AMCOST_BATCHES:-1024 8192} \
        --duration 0.5 --repeats 3 ;;
  tune)  # issue 22's full-body tuning study at GPU size, split over calls by TUNE_ARGS
    # (e.g. "--methods adam --skip-eval", then "--methods cmaes --skip-eval", then
    # "--eval-only"); each call gets the last one's $OUT/tune.tgz back through TUNE_IN
    [ -n "${TUNE_IN:-}" ] && { tar -xzf "$TUNE_IN" -C "$OUT" || exit 4; }
    mkdir -p "$OUT/tune"
    # shellcheck disable=SC2086
    run ${T_TUNE:-580} python3 studies/tune_fullbody.py --gpu --out "$OUT/tune" ${TUNE_ARGS:-}
    # $OUT brings back at most 8 files: the study's outputs travel as one archive
    tar -czf "$OUT/tune.tgz" -C "$OUT" tune && rm -rf "$OUT/tune" ;;
  determinism)  # the same sweep twice, then twice with --deterministic (XLA's deterministic
    # GPU ops, as a user asks for them)
    for det in "" "--deterministic"; do
      for k in 1 2; do
        # shellcheck disable=SC2086
        run ${T_DET:-150} python3 -m capjax sweep --out "/tmp/det${det:+_on}_$k" $det \
            --no-plots --no-progress --set "axes.impulse={start = 0.0, stop = 40.0, num = 81}" \
            --set simulation.duration=3.5
      done
    done
    run 60 python3 studies/same_results.py /tmp/det_1 /tmp/det_2
    run 60 python3 studies/same_results.py /tmp/det_on_1 /tmp/det_on_2 /tmp/det_1 ;;
  parts)  # compile time per part of the closed loop
    run ${T_PARTS:-150} python3 studies/compile_parts.py --batch 16384 ;;
  esac
done
log done
