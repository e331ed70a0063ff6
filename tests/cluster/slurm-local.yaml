# uqdrill cluster profile of the tests: the single-node test SLURM of `.ci/slurm up` (this host
# is its only node), everything on the loopback, TLS on. The tests copy it and change a field or
# two (log and credential directories under the test's tmp_path, a wrong queue, ...).
#   .ci/slurm up && uqdrill run STUDY.py --cluster tests/cluster/slurm-local.yaml
type: slurm
description: test SLURM on this host, 1-core 1 GB worker jobs, loopback, TLS
cluster:                     # keyword arguments of dask_jobqueue.SLURMCluster
  queue: debug
  account: null
  cores: 1
  processes: 1
  memory: 1GB
  walltime: "00:10:00"
  job_name: uqdrill-test
  interface: lo              # scheduler and workers on 127.0.0.1 only
  security: true             # TLS, temporary credentials written to shared_temp_directory
  shared_temp_directory: ~/.dask-jobqueue
  log_directory: logs/dask-jobqueue
  death_timeout: 15          # a worker whose scheduler is gone (driver killed) exits after 15 s
  scheduler_options:
    dashboard: false
    dashboard_address: "127.0.0.1:0"
watchdog: 120                # the test jobs start in seconds
adapt:
  minimum_jobs: 2            # the node has 2 cores: 2 jobs run, more wait in the queue
  maximum_jobs: 2
