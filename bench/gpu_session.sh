#!/usr/bin/env bash
# GPU-machine batch for the lent device (see docs/splat/gpu.md): install the carried wheels, build
# gsplat once, then run the named sections; every result lands as JSON/logs under $OUT.
#
#   bash bench/gpu_session.sh setup tests perception splat          # one call
#   bash bench/gpu_session.sh setup scaling process:out/gpu_demo     # a second call
#   bash bench/gpu_session.sh install demo     # splatr demo end to end (no gsplat build needed)
#   bash bench/gpu_session.sh setup 'sweep:study__dev__0:base:;sh3:sh_degree=3'   # trainer sweep
#
# Carry `.whl` (wheels the machine lacks: gsplat, zarr, numcodecs, donfig, google-crc32c, mcap,
# mcap-protobuf-support, foxglove-schemas-protobuf, zstandard, open_clip_torch, ftfy, wcwidth,
# segment_anything) and the recordings the sections read (`.cache/splat_bench` for splat/scaling,
# a recorded dataset for process:DATASET).
set -u
OUT=${OUT:-/tmp/gpu_out}
mkdir -p "$OUT"
ROOMS=.cache/splat_bench/rooms
export PYTHONPATH="$PWD:/tmp/pylib${PYTHONPATH:+:$PYTHONPATH}"
export TORCH_CUDA_ARCH_LIST=9.0 MAX_JOBS=$(nproc) HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
export TORCH_EXTENSIONS_DIR="$PWD/.torch_extensions"

section() { echo "=== $1 $(date +%T)"; }

for s in "$@"; do
  case "$s" in
  install|setup)
    section "$s"
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
    python3 -m pip install --quiet --no-deps --target /tmp/pylib .whl/*.whl 2>&1 | tail -2
    [ "$s" = install ] && continue  # wheels only; setup also builds gsplat
    python3 - <<'EOF' | tee "$OUT/versions.txt"
import importlib, torch
print("torch", torch.__version__, "cuda", torch.version.cuda)
for m in ("gsplat", "zarr", "mcap", "zstandard", "open_clip", "segment_anything", "cv2", "pyarrow",
          "scipy", "click", "rich", "numba", "PIL", "open3d", "skfmm", "mujoco", "transformers"):
    try:
        mod = importlib.import_module(m); print(m, getattr(mod, "__version__", "?"))
    except Exception as e:
        print(m, "MISSING", e)
EOF
    t0=$(date +%s.%N)
    python3 -c "from gsplat.cuda._backend import _C; print('gsplat _C', _C is not None)" 2>&1 | tail -3
    python3 -c "import sys; print('gsplat_build_s', round(float(sys.argv[2]) - float(sys.argv[1]), 1))" "$t0" "$(date +%s.%N)" | tee -a "$OUT/versions.txt"
    ;;
  tests)
    section tests
    python3 -m pytest -q -m gpu -p no:cacheprovider \
      tests/splatr_pipeline/test_splat_rasterize.py tests/splatr_pipeline/test_perception_models.py \
      tests/splatr_pipeline/test_splat_sh.py \
      2>&1 | tail -15 | tee "$OUT/pytest_gpu.txt"
    python3 bench/splat_parity.py --out "$OUT/parity.json" 2>&1 | tail -3
    ;;
  perception)
    section perception
    python3 bench/bench_perception.py --synthetic 2 --profile geometric --device cuda \
      --out "$OUT/perception_geometric_cuda.json" 2>&1 | tail -3
    python3 bench/bench_perception.py --synthetic 2 --profile foundation --random-weights \
      --device cuda --sam vit_h --out "$OUT/perception_foundation_cuda.json" 2>&1 | tail -3
    ;;
  splat)
    section splat
    python3 bench/bench_splat.py --walkthrough $ROOMS/livingroom__dev__0/walkthrough \
      $ROOMS/kitchen__dev__0/walkthrough $ROOMS/study__dev__0/walkthrough \
      --unshuffle $ROOMS/livingroom__dev__0/unshuffle --preset full --device cuda \
      --png "$OUT/goal_vs_walkthrough_gpu.png" --out "$OUT/bench_splat_full.json" 2>&1 | tail -8
    ;;
  splat2)
    section splat2
    python3 bench/bench_splat.py --walkthrough $ROOMS/study__dev__0/walkthrough \
      $ROOMS/livingroom__dev__0/walkthrough --preset full --device cuda \
      --png "$OUT/goal_vs_walkthrough_gpu.png" --out "$OUT/bench_splat_full.json" 2>&1 | tail -8
    ;;
  sweep:*)
    # sweep:ROOM[+ROOM...]:VARIANT[;VARIANT...], VARIANT = NAME:FIELD=VALUE,... (bench_splat.py --variant)
    spec=${s#sweep:}; rooms=${spec%%:*}; vars=${spec#*:}
    section "sweep $rooms"
    wt=(); for r in ${rooms//+/ }; do wt+=("$ROOMS/$r/walkthrough"); done
    va=(); IFS=';' read -ra vv <<< "$vars"; for v in "${vv[@]}"; do va+=(--variant "$v"); done
    python3 bench/bench_splat.py --walkthrough "${wt[@]}" --preset full --device cuda "${va[@]}" \
      --out "$OUT/bench_splat_sweep_${rooms//+/_}.json" 2>&1 | grep -E '^\{"variant|Error|error' | tail -20
    ;;
  demo)
    # `splatr demo` end to end: carry .whl_sim (MuJoCo wheels, scikit-fmm source + its build
    # tools, glvnd's EGL loader) and .cache/world_assets (scripts/pack_world_assets.py --rooms tiny)
    section demo
    python3 -m pip install --quiet --no-deps --target /tmp/pylib .whl_sim/*.whl 2>&1 | tail -2
    python3 -m pip install --quiet --no-deps --target /tmp/mbuild .whl_sim/build/*.whl 2>&1 | tail -2
    PATH=/tmp/mbuild/bin:$PATH PYTHONPATH=/tmp/mbuild python3 -m pip wheel --quiet --no-deps \
      --no-build-isolation -w /tmp/skfmm .whl_sim/build/scikit_fmm-*.tar.gz 2>&1 | tail -3
    python3 -m pip install --quiet --no-deps --target /tmp/pylib /tmp/skfmm/*.whl 2>&1 | tail -2
    (ldconfig -p | grep -iE 'libEGL|libOSMesa|libGLX_nvidia|libnvidia-egl' || echo "no EGL/OSMesa in ldconfig") \
      | tee "$OUT/gl_libs.txt"
    export LD_LIBRARY_PATH="${LD_LIBRARY_PATH:+$LD_LIBRARY_PATH:}$PWD/.whl_sim/gl"
    if ldconfig -p | grep -q libEGL_nvidia && [ ! -d /usr/share/glvnd/egl_vendor.d ]; then
      echo '{"file_format_version":"1.0.0","ICD":{"library_path":"libEGL_nvidia.so.0"}}' > /tmp/10_nvidia.json
      export __EGL_VENDOR_LIBRARY_FILENAMES=/tmp/10_nvidia.json
    fi
    export PYTHONPATH="$PWD/.cache/world_assets:$PYTHONPATH" SPLATR_CACHE_DIR=/tmp/splatr_cache
    /usr/bin/time -v python3 -m splatr_pipeline demo --out /tmp/demo_gpu 2>&1 | tail -60 \
      | tee "$OUT/demo_gpu.txt"
    cp /tmp/demo_gpu/timings.json "$OUT/demo_gpu_timings.json" 2>/dev/null
    cp /tmp/demo_gpu/*.html "$OUT/" 2>/dev/null
    ;;
  perception_ds:*)
    # perception_ds:DATASET: the geometric profile on recorded embedded episodes (carry a dataset
    # of recordings only; its pointcloud/splat/render stages are made here, untrained splats as in
    # the eval tables), then its seconds per unshuffle frame and quality on CUDA
    ds=${s#perception_ds:}
    section "perception_ds $ds"
    rm -rf /tmp/ds_perc && cp -r "$ds" /tmp/ds_perc
    python3 -m splatr_pipeline process /tmp/ds_perc --stages pointcloud,splat,render --device cuda \
      --profile geometric --set splat.steps=0 --set splat.max_init_gaussians=100000 \
      --set render.backend=torch 2>&1 | grep -vE 'it/s|s/it' | tail -8
    python3 bench/bench_perception.py --dataset /tmp/ds_perc --goal-views render \
      --profile geometric --device cuda --out "$OUT/perception_geometric_ds_cuda.json" 2>&1 | tail -3
    ;;
  scaling)
    section scaling
    python3 bench/bench_splat.py --walkthrough $ROOMS/livingroom__dev__0/walkthrough \
      --preset full --device cuda --scaling --torch-compare-steps 300 \
      --out "$OUT/bench_splat_scaling.json" 2>&1 | tail -8
    ;;
  process:*)
    ds=${s#process:}
    section "process $ds"
    cp -r "$ds" /tmp/ds_gpu
    /usr/bin/time -v python3 -m splatr_pipeline process /tmp/ds_gpu --device cuda \
      --profile geometric --preset demo 2>&1 | tail -40 | tee "$OUT/process_gpu.txt"
    python3 - <<'EOF' | tee "$OUT/process_gpu_stages.json"
import json, pathlib
rows = {}
for p in pathlib.Path("/tmp/ds_gpu/episodes").rglob("stage.json"):
    d = json.loads(p.read_text())
    rows[d["stage"]] = d.get("seconds")
print(json.dumps(rows, indent=1))
EOF
    ;;
  *) echo "unknown section $s" ;;
  esac
done
section done
