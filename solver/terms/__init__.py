"""The energy terms: shape (ARAP, Laplacian), part volumes, contacts and penetrations, and their groups."""
