# LCR-Net retrieval mode: KPEncoder + NetVLAD descriptor (the checkpoint carries its model config),
# squared L2 distances in a FAISS index.
name: lcrnet
checkpoint: weights/lcrnet_sim.pt
device: cpu
threads: 1              # torch threads; on a busy 2-core machine one is faster than two
index: auto             # flat (exact) | ivf | hnsw | auto: flat, then switch_to past switch_at keys
switch_at: 50000        # auto: exact search until this many keys, then switch_to
switch_to: ivf          # auto: ivf (recall@1 1.0 on 1M keys in benchmarks/bench_index.py) | hnsw
nlist: 1024             # ivf: inverted lists
nprobe: 16              # ivf: lists searched per query
hnsw_m: 32              # hnsw: links per node
ef_search: 64           # hnsw: search breadth
train_size: 0           # ivf: keys gathered (exact search) before training; 0: 40 x nlist
num_candidates: 0       # index results fetched before the top k are kept (0: k)
# Metres (null: all points). weights/lcrnet_sim.pt was trained on scans cropped to 50 m, but its global
# descriptor tells open places apart by what lies beyond: on the held-out highway (open road, hills) the
# AUC is 0.774 at 50 m and 0.893 at 80 m, Scan Context's own range (weights/MODEL_CARD.md).
# Registration keeps 50 m (lcrnet_lgr.yaml): where the crops differ, a scan is encoded once for each.
max_range: 80.0
# Encoder outputs of the latest scans. With registration's crop they are one cache (its size: the larger);
# with another crop (80 m here, 50 m there) this one only serves a scan described twice, and each entry
# keeps the whole encoder pyramid (never decoded): 32 of them were ~290 MB on 64 x 1024 scans.
cache_size: 2
