# uqdrill cluster profile: PBS / Torque through dask-jobqueue (pip install 'uqdrill[cluster]').
#   uqdrill run studies/friction_stiffness.py --cluster pbs [--workers N]
type: pbs
description: PBS worker jobs, 1 core each, recycled before the wall-time limit
cluster:                     # keyword arguments of dask_jobqueue.PBSCluster
  queue: workq
  account: null
  cores: 1
  processes: 1
  memory: 4GB
  walltime: "01:00:00"
  job_name: uqdrill-worker
  # the compute nodes' network (EDIT); TLS with temporary credentials: see slurm.yaml and docs/cluster.md
  interface: ib0
  security: true
  shared_temp_directory: ~/.dask-jobqueue
  local_directory: $TMPDIR
  log_directory: logs/dask-jobqueue
  job_script_prologue:
    - source ~/venvs/uqdrill/bin/activate
  worker_extra_args: ["--lifetime", "55m", "--lifetime-stagger", "4m"]
  scheduler_options:
    dashboard: false           # the dashboard has no authentication: off (docs/cluster.md: a tunnel to 127.0.0.1)
    dashboard_address: "127.0.0.1:0"   # the scheduler's HTTP routes (health, metrics) on this machine only
watchdog: 1800               # worker jobs may wait in the queue: stop only after 30 min without progress
adapt:
  minimum_jobs: 1
  maximum_jobs: 32
