"""Generated and compiled code: the C compiler, the private compile cache, compiled step loops."""
