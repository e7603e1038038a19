"""Target configurations shipped with the package (``auvrig target serve --config NAME``)."""
