# Shared by gpu_call.sh and gpu_call_min.sh (sourced with NEW_COMMIT BASE_DIR as $1 $2): the
# trees, the GPU's name (into the log: $OUT brings back at most 8 files), the log filter F, the
# elapsed-time marker `el` and `run DIR COMMIT CMD...` (CMD in DIR, its rows labelled COMMIT).
export PYTHONUNBUFFERED=1
NEW=$1; B=$(cd "$2" && pwd); BASE=$(cat $B/COMMIT); R=$PWD
nvidia-smi --query-gpu=name,clocks.max.sm,power.limit --format=csv,noheader
F="grep -v ^W\|^I0\|^E0\|^#"
t0=$(date +%s); el() { echo "## t=$(( $(date +%s) - t0 ))s $*"; }
run() { d=$1; c=$2; shift 2; (cd $d && BENCH_COMMIT=$c PYTHONPATH=$PWD "$@" 2>&1 | $F); }
