"""The base every room uses: errors (``errors``), atomic writes and weights-only loads (``io``), status logging
(``logs``) and label-map drawing (``viz``). Nothing here imports another ulrzoo room but ``data.classes``."""
