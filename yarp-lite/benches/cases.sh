# The `yarp-lite bench` cases that loopback.sh and ab.sh run (sourced, not run).
# shellcheck disable=SC2034
cases=(
  "rpc"
  "stream"
  "stream --carrier fast_tcp"
  "stream --carrier udp --count 20000"
  "pingpong"
  "stream --blob --size 1048576"
  "stream --blob --size 1048576 --carrier shm"
  "stream --carrier shm"
  "pingpong --carrier shm"
  "rpc --blob --size 1048576 --count 500"
)
