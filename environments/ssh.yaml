# uqdrill cluster profile: workers on machines reached by SSH (distributed.SSHCluster,
# needs asyncssh: pip install 'uqdrill[cluster]'). Every host needs the same Python
# environment with uqdrill installed, and key-based SSH login.
#   uqdrill run studies/quick.py --cluster ssh
type: ssh
description: scheduler on the first host, workers on the others
cluster:                     # keyword arguments of distributed.SSHCluster
  hosts: [node0, node1, node2]   # first: scheduler; the rest: one worker process group each
  connect_options:
    known_hosts: null        # or a path; see asyncssh.connect
  worker_options:
    n_workers: 4             # worker processes per host (one per core)
    nthreads: 1
  scheduler_options:
    port: 0
    dashboard_address: null
  remote_python: ~/venvs/uqdrill/bin/python
