//! amg's engine: the grid and its file formats, the Gaussian-process crowd layer, the
//! fusion into a cost map, planning, and the live [`session::Session`] that owns them on
//! one [`backend::Backend`] (the CPU, or the GPU through wgpu).
//!
//! # Features
//!
//! - `gpu` (default): the GPU backend (the WGSL kernels in `shaders/`, through wgpu).
//!   Without it (`default-features = false`) the engine is its CPU paths alone, with no
//!   wgpu in the build, and [`backend::open`] answers `gpu` with an error.
//! - `test-hooks`: hooks for amg's own tests; not for users.
//!
//! The engine has no HTTP client, no DDS and no replay harness: the labeller (amg-label),
//! the ROS 2 messages (amg-ros), the crowd replay (amg-replay) and the Python package
//! (amg-py) are crates of their own on top of it.
//!
//! The data model follows the project's design notes: a [`GridSpec`] with row 0 at the
//! *top* of the image, observations in metres, float layers as `.npy` beside a
//! map_server YAML that names their grid.
//!
//! # Example
//!
//! ```
//! use amg_engine::{GridSpec, gp::{GpHyper, GpModel, PredictMode, TrainingSet}};
//! use amg_engine::observation::Observation;
//!
//! // A 10 m × 5 m map of 0.5 m cells; one crowd answer and one free answer.
//! let grid = GridSpec::new(20, 10, 0.5, [0.0, 0.0]).unwrap();
//! let obs = vec![Observation::new(2.0, 2.0, 1.0), Observation::new(8.0, 3.0, 0.0)];
//! let data = TrainingSet::from_observations(&obs).unwrap();
//! let model = GpModel::fit(&data, GpHyper::default()).unwrap();
//! let layer = model.predict_grid(&grid, PredictMode::default(), None).unwrap();
//! assert_eq!(layer.mean.len(), 200);
//! assert!(layer.variance.iter().all(|v| *v >= 0.0));
//! // Near the crowd answer the mean is high; far from both, it is the prior mean 0.
//! let (r, c) = grid.world_to_cell(2.0, 2.0).unwrap();
//! assert!(layer.mean[grid.index(r, c)] > 0.7);
//! ```

pub mod backend;
pub mod costmap;
pub mod error;
mod font;
pub mod formats;
pub mod gp;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod grid;
pub mod kernel;
pub mod memory;
pub mod observation;
pub mod plan;
pub mod render;
pub mod session;
mod simd;

pub use error::{Endpoint, Error, PlanFailure, Result};
pub use grid::GridSpec;
