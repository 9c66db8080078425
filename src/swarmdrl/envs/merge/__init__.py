"""The multi-vehicle ramp merge of chapter 4 (``merge-v0``), on highway-env."""
