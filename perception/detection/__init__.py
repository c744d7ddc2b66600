"""UniMT: LiDAR-camera 3D detection (voxel/sparse-conv LiDAR branch, ConvNeXtV2 image branch, Multi-modal Mamba
Encoder fusion, SECOND BEV backbone, DETR-like decoder with 3D Multi-modal Deformable Attention)."""
