"""Plain-numpy oracles of the Warp kernels, used only by tests and benches."""
