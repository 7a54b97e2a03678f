set -e
for tree in /work/queue-tree /work/main; do
  tag=$( [ $tree = /work/main ] && echo after || echo before )
  cd $tree && PYTHONPATH=$tree python scripts/experiment1/reliability.py --label online_$tag --first-seed 2000000 --stage "table4=default,A:0.75,B:0.75,C:0.75:64" --stage "paper=location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20:32" --out /tmp/online_cmp
done
