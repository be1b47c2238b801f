# Speed benchmarks that print ratios: `python -m ptnet.tasks.bench [figures=[1,6]] [repeats=7]`
# (the figures: src/ptnet/tools/bench.py and bench_data.py). Timed on the default training config.
defaults:
  - _self_
  - paths: default
  - hydra: default

task_name: bench
figures: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]   # 1-3 run together; 9 needs scale_root; 10: the scene encoder
repeats: 7                   # timed runs per figure (the median is printed)
processes: 1                 # fresh processes that each time the figures, one after the other;
                             # above 1, each row's ratios over them follow (median, range)
figure_threads: [1, 2]       # intra-op thread counts of figures 1-3 and 10
av2: ${oc.env:PTNET_AV2_SAMPLES,../shared/data/av2}   # AV2 samples (motion_forecasting/) of figure 5
cache_dir: .cache/ptnet-bench   # the data figure's sample cache (4)
trainer_batches: 80          # timed batches per trainer run (6, 8)
trainer_cache_dir: null      # sample cache of the default config for 6 and 8 (null: the config's own)
scale_root: null             # an AV2-format dataset (e.g. the exported town) for figure 9
scale_scenarios: 100         # scenarios timed in figure 9
