# uqdrill cluster profile: SLURM through dask-jobqueue (pip install 'uqdrill[cluster]').
#   uqdrill run studies/bit_rock_uncertainty.py --cluster slurm [--workers N]
# Run the driver on a login node (or in a small job); it submits worker jobs with sbatch.
# Edit queue/account/walltime and the prologue that activates your environment.
type: slurm
description: SLURM worker jobs, 1 core each, recycled before the wall-time limit
cluster:                     # keyword arguments of dask_jobqueue.SLURMCluster
  queue: normal
  account: null
  cores: 1                   # one single-threaded worker per job ...
  processes: 1
  memory: 4GB
  walltime: "01:00:00"
  job_name: uqdrill-worker
  interface: null            # e.g. ib0 for the cluster network
  local_directory: $TMPDIR
  log_directory: logs/dask-jobqueue
  job_script_prologue:
    - source ~/venvs/uqdrill/bin/activate
  # workers retire before the job's wall time; adapt() replaces them
  worker_extra_args: ["--lifetime", "55m", "--lifetime-stagger", "4m"]
  scheduler_options:
    dashboard_address: null
adapt:                       # or `scale: {jobs: 16}` for a fixed size; --workers N overrides both
  minimum_jobs: 1
  maximum_jobs: 32
