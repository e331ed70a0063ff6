# uqdrill cluster profile: workers on machines reached by SSH (distributed.SSHCluster,
# needs asyncssh: pip install 'uqdrill[cluster]'). Every host needs the same Python
# environment with uqdrill installed, and key-based SSH login.
#   uqdrill run studies/quick.py --cluster ssh
type: ssh
description: scheduler on the first host, workers on the others
cluster:                     # keyword arguments of distributed.SSHCluster
  hosts: [node0, node1, node2]   # first: scheduler; the rest: one worker process group each
  connect_options: {}        # asyncssh.connect options; host keys are checked against ~/.ssh/known_hosts
                             # (connect once with plain ssh first); known_hosts: PATH for another file
  worker_options:
    n_workers: 4             # worker processes per host (one per core)
    nthreads: 1
  scheduler_options:
    port: 0
    dashboard: false         # the dashboard has no authentication: off (docs/cluster.md)
    dashboard_address: "127.0.0.1:0"   # the scheduler's HTTP routes (health, metrics) on its host only
    # interface: eth0        # bind the scheduler to the hosts' private network only (docs/cluster.md);
                             # TLS for SSH clusters is set in the dask configuration of every host (docs/cluster.md)
  remote_python: ~/venvs/uqdrill/bin/python
