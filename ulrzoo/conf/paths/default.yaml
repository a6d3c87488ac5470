output_dir: ${oc.env:ULRZOO_OUTPUT,outputs}
cache_dir: ${oc.env:ULRZOO_CACHE,.cache/ulrzoo}     # memoized stages (hr_seg, sr_pretrain)
weights_dir: ${oc.env:ULRZOO_WEIGHTS,weights}       # local pretrained files; nothing is downloaded
