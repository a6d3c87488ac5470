# `ulrzoo privacy` (ulrzoo/cli/privacy.py): the privacy evaluation's settings, composed with Hydra from this
# folder (ulrzoo.privacy.settings). Every command-line key=value overrides one of them; an unknown key is refused
# with the nearest ones. Each evaluator's own settings are conf/privacy/evaluator/<name>.yaml, at evaluator.<name>.
defaults:
  - data: privacy_synthetic     # privacy_synthetic | privacy_folder (data/<name>.yaml)
  - _self_

evaluators: [ocr, face, face_id] # on the command line: evaluator=ocr,face,face_id,vlm (any subset of the registered ones)
resolutions: [384, 32, 16, 8]   # raw views at these sides (resolutions=384,8)
show: bicubic                   # how a low-resolution view is shown: bicubic | nearest (upsampled to 384) | as_is
ckpt: []                        # models whose SR output is scored (repeatable: ckpt=A ckpt=B)
attack: []                      # attackers (ulrzoo attack train), scored as "attack" rows (repeatable)
device: cpu                     # cpu | cuda | auto
out: null                       # default <paths.output_dir>/privacy/<data>
paths:
  output_dir: ${oc.env:ULRZOO_OUTPUT,outputs}   # as a run's (conf/paths/default.yaml): where out= defaults to
