//! Dynamic-size Riccati solver (being written).
