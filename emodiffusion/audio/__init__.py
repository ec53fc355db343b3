"""Audio: loading and resampling (loading.py), features and encoders."""
