# A user's set (ulrzoo.privacy.folder): DIR/<category>/<image>, optional labels/ and ground_truth.json.
root: null          # DIR (required)
label_map: paper14  # how labels/ PNGs map to the 14 classes (as data=folder)
