"""Training and testing one run: the LightningModule (``module``), the losses (``losses``), callbacks, resume,
dashboards (``loggers``), the orchestration of a run (``run``: stages, fit, test, outputs), the zoo sweeper
(``sweeper``), zero-shot evaluation of a model file (``evaluate``) and the one-screen summary (``summary``)."""
