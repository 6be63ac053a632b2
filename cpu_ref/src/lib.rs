//! amg's CPU reference: one module per kernel, named as the shaders and the engine's
//! pipelines are, written to be simple, f64 and obviously right. It depends on no other
//! crate of the workspace (and uses nalgebra where the engine uses faer), so it stays an
//! independent oracle for the engine and for the GPU backend.

pub mod fuse;
pub mod path_field;
pub mod rbf_predict;
