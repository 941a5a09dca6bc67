"""Readers and writers: the public NOCS formats, results pickles, RGB-D sequences.

Modules (imported on demand, so that ``nocs-studio eval`` does not load OpenCV):

- ``nocs_files``: per-frame files (colour, depth, composed depth, mask, coord, meta);
- ``obj_models``: model extents (``bbox.txt``, REAL ``<name>.txt``);
- ``results``: per-image results pickles (``ImageResult``, ``load_results_dir``, ``write_result``);
- ``gt_pickles``: GT pickles in the public ``gts`` layout;
- ``dataset``: ``open_nocs_dataset`` (CAMERA / REAL275 layouts) giving ``Frame`` objects;
- ``rgbd_folder``: a generic RGB-D folder (colour + depth images, intrinsics file, optional poses);
- ``sources``: ``open_source``, the one input dispatcher of ``view``, ``predict`` and ``annotate``
  (a NOCS layout or an RGB-D folder, detected automatically);
- ``gt_poses``: GT poses fitted from coord + depth (``nocs-studio gt-poses``);
- ``safe_pickle`` / ``portable_pickle``: restricted loading, numpy-1.x-compatible writing;
- ``atomic``: atomic file writes.
"""
