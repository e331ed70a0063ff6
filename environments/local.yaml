# uqdrill cluster profile: a LocalCluster on this machine (what `uqdrill run` uses by default).
#   uqdrill run studies/quick.py --cluster local [--workers N]
type: local
description: one single-threaded worker process per core, scheduler and workers on 127.0.0.1
cluster:                     # keyword arguments of distributed.LocalCluster
  n_workers: auto            # auto: one per usable core (os.sched_getaffinity)
  threads_per_worker: 1      # the model is single-threaded numba/numpy: processes, not threads
  processes: true
  host: 127.0.0.1
  dashboard_address: "127.0.0.1:0"   # a free port (the dashboard pages need bokeh)
  memory_limit: auto         # per worker: total memory / n_workers
