set -x
cd /work/main; source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
T=docs/robustness/experiment3/trained_seed100000
python scripts/experiment1/reliability.py --label trained_validated --first-seed 0 --batch-envs 4096 --stage "table4=default,A:0.75,B:0.75,C:0.75:1024" --stage "targets=default@10cw,default@10ccw,default@30cw,default@45ccw,default@60ccw,default@75cw,default@90cw,default@90ccw:512" --set init.path=$T --set "init.networks=[1719,454,848]" --out runs/t37/eval8
