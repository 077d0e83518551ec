"""Datasets apart from the simulator: the on-disk format (``dataset``), HDF5 and LeRobot
conversion (``hdf5_format``; ``lerobot_format`` out, ``lerobot_import`` in), video writing,
decoding and import (``video``, ``video_decode``, ``video_import``, ``labels``), the gallery, and the
``rhyme data`` commands that read, convert, import and export (``cli``).

Importing it loads no MuJoCo: generating episodes is the simulator's (``sim.generate``).
"""
