# One GPU call: main (.dev/base, the old code) vs this branch (.dev/perf) side by side on one card.
# Here: git -C /work/main archive ad648cd | tar -x -C /work/main/.dev/base; copy this tree to
# /work/main/.dev/perf; run: bash .dev/perf/bench/dev/gpu_call.sh <commit>  (carry .dev/perf .dev/base)
export PYTHONUNBUFFERED=1 N_ID=30000
NEW=$1; BASE=ad648cd
nvidia-smi --query-gpu=name,clocks.max.sm,clocks.sm,power.limit --format=csv,noheader | tee $OUT/gpu.txt
R=$PWD; mkdir -p /tmp/id
F="grep -v ^W\|^I0\|^E0\|^#"
run() { d=$1; c=$2; shift 2; (cd $R/.dev/$d && BENCH_COMMIT=$c PYTHONPATH=$R/.dev/$d "$@" 2>&1 | $F); }
T="-m bench tgraph --batch 262144 --n-objects 20 --impls jax --repeats 5 --min-time 0.3 --out $OUT/bench.jsonl"
run base $BASE timeout 40 python3 $T; run perf $NEW timeout 40 python3 $T
run base $BASE timeout 30 python3 $R/.dev/perf/bench/dev/gpu_tg.py dump /tmp/id
run perf $NEW timeout 50 python3 bench/dev/gpu_tg.py check /tmp/id $OUT | cut -c1-330
cd $R/.dev/perf && for v in "vfh reduce" "vfh unrolled"; do
  f=$OUT/ncu_${v// /_}.csv
  PYTHONPATH=$PWD timeout 30 ncu --section SpeedOfLight --section ComputeWorkloadAnalysis --csv --log-file $f python3 bench/dev/gpu_tg.py ncu $v > /dev/null 2>&1
  python3 bench/dev/ncu_sum.py $f | tee -a $OUT/ncu_summary.txt
done
P="-m bench plan --batch 1048576 --cases I II III --planners proposed --ref-scenes 0 --repeats 1 --out $OUT/bench.jsonl"
run base $BASE timeout 45 python3 $P; run perf $NEW timeout 45 python3 $P
G="-m bench generate --count 1000000 --batch-size 262144 --shard-size 250000 --cases I II III --planners proposed --out $OUT/bench.jsonl"
run perf $NEW timeout 60 python3 $G; run base $BASE timeout 70 python3 $G
