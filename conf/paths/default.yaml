# Relative paths resolve against the directory train.py is started from (Hydra does not chdir).
root_dir: ${oc.env:PTNET_ROOT,.}
cache_dir: ${paths.root_dir}/.cache/ptnet
output_dir: ${hydra:runtime.output_dir}
