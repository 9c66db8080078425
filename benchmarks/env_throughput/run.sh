#!/usr/bin/env bash
# Environment throughput under random actions, one core. Writes results.jsonl here.
set -euo pipefail
cd "$(dirname "$0")"
: > results.jsonl
for E in 1 16 64; do
  taskset -c 0 swarmdrl bench reach --envs "$E" --steps 2000 --json >> results.jsonl
done
taskset -c 0 swarmdrl bench reach --envs 16 --steps 500 --set num_agents=64 --set neighbours=4 --json >> results.jsonl
for E in 8 64; do
  taskset -c 0 swarmdrl bench gym:CartPole-v1 --envs "$E" --steps 2000 --json >> results.jsonl
done
