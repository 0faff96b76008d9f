//! The network: weights, layers, backbone, MPP and CMP decoders.
