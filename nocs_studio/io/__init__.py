"""Readers and writers: the public NOCS formats, results pickles, RGB-D sequences."""
