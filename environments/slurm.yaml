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
  # Network: the scheduler (started here, by the driver) and the workers bind to this interface
  # only, not to every interface of the login node. EDIT: the compute nodes' network
  # (`ip -br addr` on a node; often ib0 or eth0). docs/cluster.md says what is exposed.
  interface: ib0
  # TLS with temporary credentials (distributed.security.Security.temporary(), made for this run):
  # every connection is encrypted and only processes holding the credentials can connect, other
  # users of the login node included. The workers' key and certificate are written (readable by
  # you only) to shared_temp_directory, which the compute nodes must see.
  security: true
  shared_temp_directory: ~/.dask-jobqueue
  local_directory: $TMPDIR
  log_directory: logs/dask-jobqueue
  job_script_prologue:
    - source ~/venvs/uqdrill/bin/activate
  # workers retire before the job's wall time; adapt() replaces them
  worker_extra_args: ["--lifetime", "55m", "--lifetime-stagger", "4m"]
  scheduler_options:
    dashboard: false           # the dashboard has no authentication: off (docs/cluster.md: a tunnel to 127.0.0.1)
    dashboard_address: "127.0.0.1:0"   # the scheduler's HTTP routes (health, metrics) on this machine only
watchdog: 1800               # worker jobs may wait in the queue: stop only after 30 min without progress
adapt:                       # or `scale: {jobs: 16}` for a fixed size; --workers N overrides both
  minimum_jobs: 1
  maximum_jobs: 32
