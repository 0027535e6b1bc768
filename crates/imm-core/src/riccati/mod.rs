//! The fixed-size Hamiltonian-eigenvector Riccati solver (being written).
