#!/usr/bin/env bash
# pybullet 3.2.7's source without its bundled robot data, for machines with no pybullet wheel
# (Python 3.12) and no network: pybullet_peer.py loads the reference URDFs, not pybullet_data.
#
#   here (network):   reference/pybullet_source.sh OUT.tgz          # ~6 MB instead of 80 MB
#   there (no net):   tar xzf OUT.tgz -C /tmp/pb && (cd /tmp/pb/pybullet-3.2.7 &&
#                       python3 setup.py build_ext --inplace)        # 69 s on 16 cores
#                     export PYTHONPATH=$PYTHONPATH:/tmp/pb/pybullet-3.2.7/examples/pybullet/gym
set -euo pipefail
out=$(realpath -m "${1:?usage: pybullet_source.sh OUT.tgz}")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
python3 -m pip download -q --no-deps --no-binary=:all: pybullet==3.2.7 -d "$work"
tar xzf "$work"/pybullet-3.2.7.tar.gz -C "$work"
gym="$work/pybullet-3.2.7/examples/pybullet/gym"
rm -rf "$gym/pybullet_envs"
find "$gym/pybullet_data" -mindepth 1 -maxdepth 1 -not -name __init__.py -exec rm -rf {} +
tar czf "$out" -C "$work" pybullet-3.2.7
ls -la "$out"
