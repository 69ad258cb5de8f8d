#!/usr/bin/env bash
# The GPU runs of the study and of the benchmarks, in stages of a few minutes each (each
# stage can be repeated: the matrix runs skip finished cases). Every stage stays under
# 9 minutes on one H100.
#
#   bash tools/gpu_runs.sh STAGE OUT_DIR
#
# A kernel cache built here without a GPU (python tools/build_kernel_cache.py --out .wpcache)
# and carried to the GPU machine spares it the compilation: the stages use ./.wpcache when
# it is there (WARP_CACHE_PATH). The JSON lines of the benchmark stages go to
# OUT_DIR/bench_coupled.jsonl (appended), the material of docs/results/bench_coupled.jsonl.
#
# stages of the study (wall times measured on one H100 80GB with the previous footpad coupling):
#   paper     21 cases at `paper`                                  (~2 min)
#   honeycomb the 21 cases with honeycomb cartridges at `paper`    (~1.5 min)
#   fine      21 cases at `fine`                                   (~2.5 min)
#   finer7    case 7 at `finer`, the whole second                  (~1 min)
#   domain    case 7 at `paper` on the box doubled horizontally    (~20 s)
#   finer     21 cases at `finer` (repeat until all are done)      (~12 min in total)
#   bench     step benchmark at 1 M, 8 M, 32 M particles           (~2 min)
#   largest   step benchmark at 250 M and 350 M particles, one process each (LARGEST_SIZES)
# stages of the coupled step on the GPU (tools/bench_coupled.py; expected times with the
# targets met):
#   gputests  the gpu-marked tests: captured coupled step vs plain launches, the lander
#             on the GPU vs on the CPU, the particle contact in a graph     (~1.5 min)
#   coupled7  case 7 at `finer` (14.2 M particles), checkpoints at their default: the
#             captured step untimed (wall time; also with the lander advance on a second
#             stream, --overlap), with phase timers and a profile of one
#             step, with plain launches (contact share), with checkpoints every 0.25 s,
#             and the former arrangement (lander on the CPU, node-band collider, plain
#             launches, no time-step ladder; and the particle contact with the lander on
#             the CPU)                                                        (~4 min)
#   matrix    the 21 paper cases at `finer`, per case and in all (one process, outputs and
#             plots as regolith matrix writes them)                           (<= 5 min)
#   stepcmp   coupled step against the bare soil step of the same 14.2 M particles, graphs
#             and plain launches                                              (~1 min)
#   settle    building and settling a fresh 14.2 M-particle block: present; former settling
#             schedule; former schedule and NumPy seeding (where the former 17 s went) (~1.5 min)
#   patches   cases 7 and 9 at `fine` and `finer`, the box against one patch per footpad,
#             0.3 s; case 21 (sliding pads, patches following) the whole second; case 7 on
#             the patches at `finest` (12.5 mm, 23.6 M particles)                (~4 min)
#   memory    case 7 in the box at `finest` (12.5 mm, 113 M particles): memory pool
#             high-water mark per particle, a few steps                      (~2.5 min)
#   newton    regolith_sim (particle contact, its step as a CUDA graph) against Newton's
#             implicit MPM, then regolith_sim alone with plain launches, and the node-band
#             collider for reference                                         (~4 min; needs `newton`)
# stages of the convergence study (regolith converge on the per-footpad patches):
#   ladder    the refinement ladder paper, fine, finer, finest of the cases in LADDER_CASES
#             (default 07 09: case numbers of cases/paper), 0.4 s, with the gap and CFL
#             checks at finest -> OUT_DIR/converge_case_XX/                   (~2.5 min a case);
#             LADDER_TAU=1 adds case 4 with soil 2 regularised (cases/convergence/case_04_tau10ms.toml)
#   patchmatrix the 21 cases on the patches (cases/paper_patches) at PATCH_LEVEL (default
#             finer), the whole second -> OUT_DIR/patches_<level>/            (~4 min at finer)
#   summary   tar of every summary.csv, summary.json, timeseries.csv and JSON file under OUT_DIR
#             -> OUT_DIR/summaries.tgz
set -euo pipefail
stage=${1:?stage: paper | honeycomb | fine | finer7 | domain | finer | bench | largest | gputests | coupled7 | matrix | stepcmp | settle | patches | memory | newton | ladder | patchmatrix | summary}
out=${2:?output folder}
mkdir -p "$out"
if [ -d .wpcache ] && [ -z "${WARP_CACHE_PATH:-}" ]; then export WARP_CACHE_PATH="$PWD/.wpcache"; fi
run() { echo "+ $*" >&2; "$@"; }
# the console script where the project is installed, else the module (PYTHONPATH installs)
if command -v regolith >/dev/null; then REG=(regolith); else REG=(python3 -m regolith_sim.cli); fi
BC=(python3 tools/bench_coupled.py --device cuda:0 --json "$out/bench_coupled.jsonl")
C7=cases/paper/case_07.toml
C9=cases/paper/case_09.toml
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
  gputests) run timeout 500 python3 -m pytest -m gpu -q -p no:cacheprovider tests/touchdown/test_coupled_device.py \
              tests/coupling/test_particle_contact.py tests/verification/test_validation_mpm.py 2>&1 | tee "$out/gputests.txt" ;;
  coupled7)
    run "${BC[@]}" --case $C7 --resolution finer --no-phases --label after
    run "${BC[@]}" --case $C7 --resolution finer --no-phases --overlap --label after-overlap
    run "${BC[@]}" --case $C7 --resolution finer --profile-steps 20 --label after-phases
    run "${BC[@]}" --case $C7 --resolution finer --no-graph --label after-plain-phases
    run "${BC[@]}" --case $C7 --resolution finer --no-phases --checkpoints 0.25 --label after-checkpoints-0.25s
    run "${BC[@]}" --case $C7 --resolution finer --no-phases --no-graph --lander-device cpu --contact grid --dt-ladder 0 \
      --former-settle --former-seeding --label former-grid-contact
    run "${BC[@]}" --case $C7 --resolution finer --no-phases --no-graph --lander-device cpu --dt-ladder 0 \
      --former-settle --former-seeding --label former-particle-contact ;;
  matrix)  run timeout 540 "${BC[@]}" --matrix cases/paper --resolution finer --no-phases --plots --out "$out/matrix_finer" \
             --label matrix-finer || echo "matrix stopped (exit $?): the cases done are in $out/bench_coupled.jsonl" >&2 ;;
  stepcmp)
    run "${BC[@]}" --case $C7 --resolution finer --duration 0.05 --no-phases --bare 300 --label stepcmp-graph
    run "${BC[@]}" --case $C7 --resolution finer --duration 0.05 --no-phases --no-graph --bare 100 --label stepcmp-plain ;;
  settle)
    run "${BC[@]}" --case $C7 --resolution finer --settle-only --label settle-present
    run "${BC[@]}" --case $C7 --resolution finer --settle-only --former-settle --label settle-former
    run "${BC[@]}" --case $C7 --resolution finer --settle-only --former-settle --former-seeding --label setup-former ;;
  patches)
    for c in $C7 $C9; do
      for r in fine finer; do
        run "${BC[@]}" --case $c --resolution $r --duration 0.3 --no-phases --label "patch-vs-box:box"
        run "${BC[@]}" --case $c --resolution $r --duration 0.3 --no-phases --terrain lander_patches --label "patch-vs-box:patches"
      done
    done
    for r in fine finer; do  # case 21 (v_h = 1 m/s): the pads slide 0.7 m, the patches follow them
      run "${BC[@]}" --case cases/paper/case_21.toml --resolution $r --no-phases --label "patch-vs-box:box"
      run "${BC[@]}" --case cases/paper/case_21.toml --resolution $r --no-phases --terrain lander_patches --label "patch-vs-box:patches"
    done
    run "${BC[@]}" --case $C7 --resolution finest --duration 0.3 --no-phases --terrain lander_patches --label patches-finest ;;
  memory)  run "${BC[@]}" --case $C7 --resolution finest --duration 0.01 --no-phases --label memory-finest ;;
  newton)  run python3 tools/bench_newton.py --device cuda:0 --cell 0.05,0.025 --duration 0.3 --newton-dt 0.001,0.0025 \
             --graph --contact particle | tee "$out/newton.jsonl"
           run python3 tools/bench_newton.py --device cuda:0 --cell 0.05,0.025 --duration 0.3 --only ours --contact particle \
             | tee "$out/newton_ours_nograph.jsonl"
           run python3 tools/bench_newton.py --device cuda:0 --cell 0.05,0.025 --duration 0.3 --only ours --contact grid --graph \
             | tee "$out/newton_ours_grid.jsonl" ;;
  ladder)  for n in ${LADDER_CASES:-07 09}; do
             run timeout "${LADDER_TIMEOUT:-400}" "${REG[@]}" converge cases/paper/case_$n.toml --terrain lander_patches \
               --levels ${LADDER_LEVELS:-paper,fine,finer,finest} --duration ${LADDER_DURATION:-0.4} --device cuda \
               --out "$out/converge_case_$n" --no-progress || echo "ladder of case $n stopped (exit $?)" >&2
           done
           if [ -n "${LADDER_TAU:-}" ]; then  # soil 2 regularised (relaxation_time 10 ms), docs/localisation.md
             run timeout "${LADDER_TIMEOUT:-400}" "${REG[@]}" converge cases/convergence/case_04_tau10ms.toml \
               --levels ${LADDER_LEVELS:-paper,fine,finer,finest} --duration ${LADDER_DURATION:-0.4} --device cuda \
               --out "$out/converge_case_04_tau10ms" --no-progress || echo "ladder of case 4 (tau) stopped (exit $?)" >&2
           fi ;;
  patchmatrix) lev=${PATCH_LEVEL:-finer}
           run timeout "${PATCH_TIMEOUT:-540}" "${REG[@]}" matrix cases/paper_patches --out "$out/patches_$lev" --resolution "$lev" \
             --device cuda --frame-rate 0 --no-progress || echo "matrix stopped (exit $?): repeat the stage for the rest" >&2 ;;
  summary) (cd "$out" && find . \( -name 'summary.csv' -o -name 'summary.json' -o -name 'timeseries.csv' -o -name '*.json' -o -name '*.jsonl' \) -print0 \
             | tar -czf summaries.tgz --null -T -) ; ls -l "$out/summaries.tgz" ;;
  *) echo "unknown stage: $stage" >&2; exit 2 ;;
esac
