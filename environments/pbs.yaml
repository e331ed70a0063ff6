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
  interface: null
  local_directory: $TMPDIR
  log_directory: logs/dask-jobqueue
  job_script_prologue:
    - source ~/venvs/uqdrill/bin/activate
  worker_extra_args: ["--lifetime", "55m", "--lifetime-stagger", "4m"]
  scheduler_options:
    dashboard_address: null
adapt:
  minimum_jobs: 1
  maximum_jobs: 32
