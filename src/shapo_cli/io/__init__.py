"""Every file format shapo reads or writes lives in this subpackage."""
