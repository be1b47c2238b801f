root_dir: ${oc.env:PTNET_ROOT,${hydra:runtime.cwd}}
cache_dir: ${paths.root_dir}/.cache/ptnet
output_dir: ${hydra:runtime.output_dir}
