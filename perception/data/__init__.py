"""Data loading for the perception stack: the native sequence reader, augmentation and torch Datasets.

Nothing here imports simval: these loaders read data on disk, simulated or real.
"""
