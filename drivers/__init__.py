"""The drive protocol: frame table, codecs and the controller-side drive client (see issue [can])."""
