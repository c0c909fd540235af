"""Textured meshes to multilayer stacks (DESIGN sections 3-5): the paper's method and its
baselines.

Modules, in the order the pipeline runs them
--------------------------------------------
pipeline
    The whole surface pipeline: placement on the tile, projection, colour corrections, the
    optional optimisation over views, encoding to RGBA layers (every layer whole in memory).
tiled
    The same at print resolution: the decisions on a working grid of at most 1024 px, the print
    pixels in bands on worker processes, streamed to the layer files (coarse, then fine).
mean_view, kernels
    The mean visible view direction behind the layers in front (FFT convolution with the cone
    kernel), and the shadow kernel's ambient occlusion.
raycast
    Embree ray casting against the placed mesh (first hits, nearest facing surface).
projection
    Layer by layer, front to back: ray casting along the mean view, the min-cut that keeps
    salient features on one layer (graphcut), and the naive baselines (nearest plane,
    alpha-weighted, overdraw).
graphcut, seams
    The min-cut's saliency and labels, and the salient seams a stack leaves.
shadow, bake
    The paper's shadow correction, and baking ambient occlusion into a mesh's albedo.
"""
