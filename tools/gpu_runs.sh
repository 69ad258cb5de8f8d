#!/usr/bin/env bash
# The GPU runs of the study and of the benchmarks, in stages of a few minutes each (each
# stage can be repeated: the matrix runs skip finished cases).
#
#   bash tools/gpu_runs.sh STAGE OUT_DIR
#
# A kernel cache built here without a GPU (python tools/build_kernel_cache.py --out .wpcache)
# and exported there (WARP_CACHE_PATH=$PWD/.wpcache) spares a fresh machine the compilation.
#
# stages (wall times measured on one H100 80GB with the previous footpad coupling):
#   paper     21 cases at `paper`                                  (~2 min)
#   honeycomb the 21 cases with honeycomb cartridges at `paper`    (~1.5 min)
#   fine      21 cases at `fine`                                   (~2.5 min)
#   finer7    case 7 at `finer`, the whole second                  (~1 min)
#   domain    case 7 at `paper` on the box doubled horizontally    (~20 s)
#   finer     21 cases at `finer` (repeat until all are done)      (~12 min in total)
#   bench     step benchmark at 1 M, 8 M, 32 M particles           (~2 min)
#   largest   step benchmark at 250 M and 350 M particles, one process each (LARGEST_SIZES)
#   newton    regolith_sim (its step as a CUDA graph) against Newton's implicit MPM, then
#             regolith_sim alone with plain launches                (~4 min; needs `newton`)
#   summary   tar of every summary.csv, summary.json, timeseries.csv and JSON file under OUT_DIR
#             -> OUT_DIR/summaries.tgz
set -euo pipefail
stage=${1:?stage: paper | honeycomb | fine | finer7 | domain | finer | bench | largest | newton | summary}
out=${2:?output folder}
mkdir -p "$out"
run() { echo "+ $*" >&2; "$@"; }
# the console script where the project is installed, else the module (PYTHONPATH installs)
if command -v regolith >/dev/null; then REG=(regolith); else REG=(python3 -m regolith_sim.cli); fi
case "$stage" in
  paper)   run "${REG[@]}" matrix cases/paper --out "$out/paper" --resolution paper --device cuda --frame-rate 0 --no-progress ;;
  honeycomb) run "${REG[@]}" matrix cases/paper_honeycomb --out "$out/hc" --resolution paper --device cuda --frame-rate 0 --no-progress ;;
  fine)    run "${REG[@]}" matrix cases/paper --out "$out/fine" --resolution fine --device cuda --frame-rate 0 --no-progress ;;
  finer7)  run "${REG[@]}" run cases/paper/case_07.toml --out "$out/c07_finer" --resolution finer --device cuda --frame-rate 0 --no-progress ;;
  domain)  run "${REG[@]}" run cases/convergence/case_07_domain_x2.toml --out "$out/c07_x2" --resolution paper --device cuda --frame-rate 0 --no-progress ;;
  finer)   run timeout "${FINER_TIMEOUT:-540}" "${REG[@]}" matrix cases/paper --out "$out/finer" --resolution finer --device cuda --frame-rate 0 --no-progress || true ;;
  bench)   run python3 tools/bench_gpu.py --device cuda:0 --sizes 1e6,8e6,32e6 --variants reference,red4-rot --profile --json "$out/bench.json" ;;
  largest) # one process per size: the memory pool keeps what a size freed
           for n in ${LARGEST_SIZES:-250e6 350e6}; do
             run python3 tools/bench_gpu.py --device cuda:0 --sizes "$n" --variants red4-rot --steps 5 --warmup 2 --no-check \
               --json "$out/bench_largest_$n.json" || echo "size $n failed (exit $?)" >&2
           done ;;
  newton)  run python3 tools/bench_newton.py --device cuda:0 --cell 0.05,0.025 --duration 0.3 --newton-dt 0.001,0.0025 \
             --graph | tee "$out/newton.jsonl"
           run python3 tools/bench_newton.py --device cuda:0 --cell 0.05,0.025 --duration 0.3 --only ours \
             | tee "$out/newton_ours_nograph.jsonl" ;;
  summary) (cd "$out" && find . \( -name 'summary.csv' -o -name 'summary.json' -o -name 'timeseries.csv' -o -name '*.json' -o -name '*.jsonl' \) -print0 \
             | tar -czf summaries.tgz --null -T -) ; ls -l "$out/summaries.tgz" ;;
  *) echo "unknown stage: $stage" >&2; exit 2 ;;
esac
