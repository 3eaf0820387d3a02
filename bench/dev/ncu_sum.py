import collections
import csv
import sys

try:
    rows = list(csv.reader(open(sys.argv[1])))
    hdr = next(i for i, r in enumerate(rows) if r and r[0] == "ID")
except Exception as e:
    print("ncu summary failed:", e)
    sys.exit(0)
h = rows[hdr]
agg = collections.OrderedDict()
for r in rows[hdr + 1 :]:
    d = dict(zip(h, r, strict=False))
    k = (d["ID"], d["Kernel Name"][:36], d.get("Grid Size", ""), d.get("Block Size", ""))
    agg.setdefault(k, {})[d["Metric Name"]] = (d["Metric Value"], d.get("Metric Unit", ""))
scale = {"nsecond": 1e-3, "usecond": 1.0, "msecond": 1e3, "second": 1e6}


def dur(m):
    v, u = m.get("Duration", ("0", "usecond"))
    try:
        return float(v.replace(",", "")) * scale.get(u, 1.0)
    except ValueError:
        return 0.0


tot = sum(dur(m) for m in agg.values())
name = sys.argv[1].split("/")[-1]
print(f"{name}: {len(agg)} kernels, {tot:.0f} us total")
for k, m in sorted(agg.items(), key=lambda kv: -dur(kv[1]))[:3]:
    keep = (
        "Compute (SM) Throughput",
        "Memory Throughput",
        "DRAM Throughput",
        "Executed Ipc Active",
        "Issue Slots Busy",
        "Registers Per Thread",
    )
    print(" ", k[1], k[2], k[3], f"{dur(m):.0f}us", {x: m[x][0] for x in keep if x in m})
