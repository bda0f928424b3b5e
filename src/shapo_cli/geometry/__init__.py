"""Pure geometry functions (NumPy unless named ``*_torch``); shapes and frames are in each docstring."""
