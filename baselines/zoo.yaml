# The baseline zoo: every method of the paper's tables (and ulrzoo's own extensions) as the Hydra
# overrides that produce it, with the numbers the paper reports. One registry, read by
#   python -m ulrzoo.zoo list | show NAME | run NAME [overrides]     (the zoo command)
#   python -m ulrzoo -m +sweep=table3                               (sweeps list entry names)
#   python -m ulrzoo.report DIR...                                  (paper values beside ours)
#
# Entry fields:
#   name       id for the commands and sweeps
#   label      the row's name in the paper (Deep = DeepLabV3+, DF = DFormer)
#   overrides  the overrides that make the run; any given on the command line are added after them
#   tables     the paper tables the entry is a row of, by the paper's numbers:
#                table3   mIoU / mAcc / time of every method (SUN RGB-D test)
#                table4   PSNR / SSIM / LPIPS / FID / ARI / Covering / BF / mIoU / mAcc, best of each family
#                table5   MPICD of the SR outputs
#                table6   zero-shot on the paper's real-world set (90 images, NYU-style labels)
#                table8   privacy vs segmentation across input resolutions (zero-shot on the privacy set)
#                table11  the alpha ablation
#              or `ours` for entries the paper does not have. Before these keys followed the paper, table4
#              and table5 were called table5 and table6, and table6 / table8 / table11 were zeroshot /
#              resolution / alpha. A zoo file with the old keys is refused: zeroshot/resolution/alpha by the
#              registry (naming the new key), a table5/table6 holding the old tables' metrics by the report
#              (naming the table they belong under).
#   paper      the paper's numbers, per table; metric keys are those of results.json's `test`
#              (mIoU mAcc psnr ssim lpips fid ARI covering BF MPICD) plus seconds_per_image, P_non, lr (input
#              side, table8) and alpha (table11). table3 times are per image on an RTX 4060 laptop GPU. table6
#              and table8 numbers are on the paper's real-world sets (90 NYU-style images; the privacy set),
#              not SUN RGB-D.
references:   # paper numbers that belong to no method
  table5: {GT RGB: {MPICD: 0.2524}}

entries:
  # --- Table 3: PP at 384 (the HR segmenter on HR input: the upper bound) -------------------------
  - name: pp384-sam
    label: PP-384 SAM
    overrides: [+pipeline=hr_seg, +seg=sam]
    tables: [table3, table8]
    paper:
      table3: {mIoU: 0.4201, mAcc: 0.5426, seconds_per_image: 0.0821}
      table8: {mIoU: 0.3555, mAcc: 0.4597, P_non: 0.2692}
  - name: pp384-df
    label: PP-384 DF
    overrides: [+pipeline=hr_seg, +seg=dformer]
    tables: [table3]
    paper:
      table3: {mIoU: 0.4103, mAcc: 0.5352, seconds_per_image: 0.2201}
  - name: pp384-deep
    label: PP-384 Deep
    overrides: [+pipeline=hr_seg, +seg=deeplab]
    tables: [table3]
    paper:
      table3: {mIoU: 0.4194, mAcc: 0.5369, seconds_per_image: 0.0075}

  # --- Table 3: 16x16 input ------------------------------------------------------------------------
  - name: pp-sam
    label: PP SAM
    overrides: [+pipeline=pp, +seg=sam]
    tables: [table3, table6]
    paper:
      table3: {mIoU: 0.0359, mAcc: 0.0468, seconds_per_image: 0.0800}
      table6: {mIoU: 0.0456, mAcc: 0.0792}
  - name: pp-df
    label: PP DF
    overrides: [+pipeline=pp, +seg=dformer]
    tables: [table3]
    paper:
      table3: {mIoU: 0.0560, mAcc: 0.1878, seconds_per_image: 0.2178}
  - name: pp-deep
    label: PP Deep
    overrides: [+pipeline=pp, +seg=deeplab]
    tables: [table3, table4, table5]
    paper:
      table3: {mIoU: 0.0716, mAcc: 0.1478, seconds_per_image: 0.0075}
      table4: {psnr: 20.03, ssim: 0.6124, lpips: 0.7088, fid: 263.78, ARI: 0.1220, covering: 0.3666, BF: 0.0514, mIoU: 0.0716, mAcc: 0.1478}
      table5: {MPICD: 0.2429}

  - name: srpp-sam
    label: SR+PP SAM
    overrides: [+pipeline=sr_pp, +seg=sam]
    tables: [table3]
    paper:
      table3: {mIoU: 0.0757, mAcc: 0.0935, seconds_per_image: 0.1263}
  - name: srpp-df
    label: SR+PP DF
    overrides: [+pipeline=sr_pp, +seg=dformer]
    tables: [table3, table4, table5, table6]
    paper:
      table3: {mIoU: 0.1387, mAcc: 0.2157, seconds_per_image: 0.2791}
      table4: {psnr: 20.02, ssim: 0.5598, lpips: 0.5631, fid: 218.27, ARI: 0.3370, covering: 0.4928, BF: 0.1175, mIoU: 0.1387, mAcc: 0.2157}
      table5: {MPICD: 0.2284}
      table6: {mIoU: 0.1113, mAcc: 0.1885}
  - name: srpp-deep
    label: SR+PP Deep
    overrides: [+pipeline=sr_pp, +seg=deeplab]
    tables: [table3]
    paper:
      table3: {mIoU: 0.1241, mAcc: 0.1703, seconds_per_image: 0.0542}

  - name: mmtsr-sam
    label: MMT-SR SAM
    overrides: [+pipeline=mmt_sr, +seg=sam]
    tables: [table3]
    paper:
      table3: {mIoU: 0.1450, mAcc: 0.2073, seconds_per_image: 0.1305}
  - name: mmtsr-df
    label: MMT-SR DF
    overrides: [+pipeline=mmt_sr, +seg=dformer]
    tables: [table3]
    paper:
      table3: {mIoU: 0.1311, mAcc: 0.1885, seconds_per_image: 0.2873}
  - name: mmtsr-deep
    label: MMT-SR Deep
    overrides: [+pipeline=mmt_sr, +seg=deeplab]
    tables: [table3, table4, table5, table6]
    paper:
      table3: {mIoU: 0.1640, mAcc: 0.2348, seconds_per_image: 0.0577}
      table4: {psnr: 15.91, ssim: 0.4382, lpips: 0.5151, fid: 104.43, ARI: 0.2885, covering: 0.4540, BF: 0.1303, mIoU: 0.1640, mAcc: 0.2348}
      table5: {MPICD: 0.3429}
      table6: {mIoU: 0.1650, mAcc: 0.2699}

  - name: mmtseg-sam
    label: MMT-Seg SAM
    overrides: [+pipeline=mmt_seg, +seg=sam]
    tables: [table3]
    paper:
      table3: {mIoU: 0.2736, mAcc: 0.3835, seconds_per_image: 0.1298}
  - name: mmtseg-df
    label: MMT-Seg DF
    overrides: [+pipeline=mmt_seg, +seg=dformer]
    tables: [table3, table4, table5, table6]
    paper:
      table3: {mIoU: 0.2855, mAcc: 0.3901, seconds_per_image: 0.2699}
      table4: {psnr: 20.02, ssim: 0.5598, lpips: 0.5631, fid: 218.27, ARI: 0.3704, covering: 0.5000, BF: 0.1377, mIoU: 0.2855, mAcc: 0.3901}
      table5: {MPICD: 0.2284}
      table6: {mIoU: 0.2622, mAcc: 0.3873}
  - name: mmtseg-deep
    label: MMT-Seg Deep
    overrides: [+pipeline=mmt_seg, +seg=deeplab]
    tables: [table3]
    paper:
      table3: {mIoU: 0.2580, mAcc: 0.3480, seconds_per_image: 0.0576}

  - name: fjl-sam
    label: FJL SAM
    overrides: [+pipeline=fjl, +seg=sam]
    tables: [table3]
    paper:
      table3: {mIoU: 0.2317, mAcc: 0.3315, seconds_per_image: 0.1335}
  - name: fjl-df
    label: FJL DF
    overrides: [+pipeline=fjl, +seg=dformer]
    tables: [table3]
    paper:
      table3: {mIoU: 0.2568, mAcc: 0.3603, seconds_per_image: 0.2878}
  - name: fjl-deep
    label: FJL Deep
    overrides: [+pipeline=fjl, +seg=deeplab]
    tables: [table3, table4, table5, table6]
    paper:
      table3: {mIoU: 0.2575, mAcc: 0.3601, seconds_per_image: 0.0559}
      table4: {psnr: 12.22, ssim: 0.3218, lpips: 0.5839, fid: 100.94, ARI: 0.3524, covering: 0.4917, BF: 0.1452, mIoU: 0.2575, mAcc: 0.3601}
      table5: {MPICD: 0.2765}
      table6: {mIoU: 0.2391, mAcc: 0.3648}

  # --- Ours and its ablations (DeepLabV3+) ---------------------------------------------------------
  - name: ours-wo-sad
    label: Ours w/o SAD
    overrides: [+pipeline=ours, +seg=deeplab, disc=rgb]
    tables: [table3]
    paper:
      table3: {mIoU: 0.2824, mAcc: 0.4208, seconds_per_image: 0.0577}
  - name: ours-wo-afe
    label: Ours w/o AFE
    overrides: [+pipeline=ours, +seg=deeplab, afe=vgg]
    tables: [table3]
    paper:
      table3: {mIoU: 0.3021, mAcc: 0.4503, seconds_per_image: 0.0525}
  # At scale=quick and scale=medium the AFE of ours (and ours-wo-sad) is afe=hr_seg, not in the paper
  # (conf/scale/quick.yaml: the hr_seg stage's frozen segmenter; RADIOv2.5-g needs a download and a GPU).
  - name: ours
    label: Ours
    overrides: [+pipeline=ours, +seg=deeplab]
    tables: [table3, table4, table5, table6, table8, table11]
    paper:
      table3: {mIoU: 0.3101, mAcc: 0.4620, seconds_per_image: 0.0567}
      table4: {psnr: 15.07, ssim: 0.4059, lpips: 0.4892, fid: 242.73, ARI: 0.4010, covering: 0.5271, BF: 0.1359, mIoU: 0.3101, mAcc: 0.4620}
      table5: {MPICD: 0.3248}
      table6: {mIoU: 0.3177, mAcc: 0.4608}
      table8: {lr: 16, mIoU: 0.2719, mAcc: 0.3970, P_non: 1.0}
      table11: {alpha: 0.3, mIoU: 0.3101, mAcc: 0.4620}

  # --- Table 11: the alpha ablation (alpha 0.3 is `ours`) ------------------------------------------
  - name: ours-alpha0.1
    label: Ours alpha=0.1
    overrides: [+pipeline=ours, +seg=deeplab, pipeline.alpha=0.1]
    tables: [table11]
    paper:
      table11: {alpha: 0.1, mIoU: 0.2775, mAcc: 0.3845}
  - name: ours-alpha0.5
    label: Ours alpha=0.5
    overrides: [+pipeline=ours, +seg=deeplab, pipeline.alpha=0.5]
    tables: [table11]
    paper:
      table11: {alpha: 0.5, mIoU: 0.2678, mAcc: 0.3580}
  - name: ours-alpha0.7
    label: Ours alpha=0.7
    overrides: [+pipeline=ours, +seg=deeplab, pipeline.alpha=0.7]
    tables: [table11]
    paper:
      table11: {alpha: 0.7, mIoU: 0.2594, mAcc: 0.3403}

  # --- Table 8: input resolution vs privacy (16 is `ours`; PP-SAM at 384 is pp384-sam) ------------
  - name: ours-8
    label: Ours-8
    overrides: [+pipeline=ours, +seg=deeplab, degrade.lr_size=8]
    tables: [table8]
    paper:
      table8: {lr: 8, mIoU: 0.1617, mAcc: 0.2921, P_non: 1.0}
  - name: ours-32
    label: Ours-32
    overrides: [+pipeline=ours, +seg=deeplab, degrade.lr_size=32]
    tables: [table8]
    paper:
      table8: {lr: 32, mIoU: 0.2979, mAcc: 0.4193, P_non: 0.6615}

  # --- Not in the paper: the method with the other two backbones -----------------------------------
  - name: ours-df
    label: Ours DF (ulrzoo)
    overrides: [+pipeline=ours, +seg=dformer]
    tables: [ours]
    paper: {}
  - name: ours-sam
    label: Ours SAM (ulrzoo)
    overrides: [+pipeline=ours, +seg=sam]
    tables: [ours]
    paper: {}

  # --- Not in the paper: Table 3's SAM rows with SAM's own mask decoder as the head ------------------
  # (seg.head=sam_decoder, Medical SAM Adapter's head; the rows above use ulrzoo's conv head, the default:
  # docs/BACKBONES.md). Same pipelines and settings as the row named in each label, only the head differs.
  - name: pp384-sam-dec
    label: PP-384 SAM, SAM decoder head (ulrzoo)
    overrides: [+pipeline=hr_seg, +seg=sam, seg.head=sam_decoder]
    tables: [ours]
    paper: {}
  - name: pp-sam-dec
    label: PP SAM, SAM decoder head (ulrzoo)
    overrides: [+pipeline=pp, +seg=sam, seg.head=sam_decoder]
    tables: [ours]
    paper: {}
  - name: srpp-sam-dec
    label: SR+PP SAM, SAM decoder head (ulrzoo)
    overrides: [+pipeline=sr_pp, +seg=sam, seg.head=sam_decoder]
    tables: [ours]
    paper: {}
  - name: mmtsr-sam-dec
    label: MMT-SR SAM, SAM decoder head (ulrzoo)
    overrides: [+pipeline=mmt_sr, +seg=sam, seg.head=sam_decoder]
    tables: [ours]
    paper: {}
  - name: mmtseg-sam-dec
    label: MMT-Seg SAM, SAM decoder head (ulrzoo)
    overrides: [+pipeline=mmt_seg, +seg=sam, seg.head=sam_decoder]
    tables: [ours]
    paper: {}
  - name: fjl-sam-dec
    label: FJL SAM, SAM decoder head (ulrzoo)
    overrides: [+pipeline=fjl, +seg=sam, seg.head=sam_decoder]
    tables: [ours]
    paper: {}

  # --- Not in the paper: a boundary-aware term, the fix its discussion names for the weak BF --------
  # (pipeline.weights.boundary=W: CE over the band around ground-truth boundaries, as wide as BF's tolerance;
  # alpha-weighted beside CE; compare BF and mIoU with `ours` / `ours-df` in the same seeds.)
  - name: ours-boundary
    label: Ours + boundary term (ulrzoo)
    overrides: [+pipeline=ours, +seg=deeplab, pipeline.weights.boundary=1.0]
    tables: [ours]
    paper: {}
  - name: ours-boundary-df
    label: Ours DF + boundary term (ulrzoo)
    overrides: [+pipeline=ours, +seg=dformer, pipeline.weights.boundary=1.0]
    tables: [ours]
    paper: {}

  # --- Not in the paper: an efficient Ours, the generator on the native 16x16 frame (issue #12) -------
  # (sr=rrdb_native: the same RRDB takes the 16x16 frame rather than its 96x96 bicubic copy and outputs
  # scale.native_sr_out px (paper 128, medium 64, quick 32); DeepLab segments that, its logits upsampled to HR.
  # ~19x fewer FLOPs than `ours` at paper scale (docs/PERFORMANCE.md); compare with `ours` at scale=medium or paper.)
  - name: ours-native
    label: Ours native-16 (not in paper)
    overrides: [+pipeline=ours, +seg=deeplab, sr=rrdb_native]
    tables: [ours]
    paper: {}
  # The same native network distilled from the trained paper-shaped Ours (issue #27): the ours_teacher stage (Ours
  # with sr=rrdb, trained once per data/scale/seed in the stage cache) gives its HR logits, and the student adds
  # the KL term to ours' losses (pipeline.weights.kd, pipeline.kd_temperature; conf/pipeline/ours_distilled.yaml).
  # The teacher's training time is a stage's: results.json's wall_seconds.stages counts it when it was trained.
  - name: ours-distilled
    label: Ours native-16 distilled (not in paper)
    overrides: [+pipeline=ours_distilled, +seg=deeplab, sr=rrdb_native]
    tables: [ours]
    paper: {}
