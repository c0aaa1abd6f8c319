//! Kiln's end-to-end tests, built as one binary (ripgrep's layout): each file
//! below is a module, so the suite compiles and links the `kiln` dependencies
//! (wgpu through kiln-runtime among them) once.

mod common;

mod alpha;
mod bad_input;
mod check;
mod denoise;
mod directional;
mod docs;
mod encodings;
mod faults;
mod fuzz;
mod lightmap;
mod mapping;
mod mixed;
mod normal;
mod preview;
mod probes;
mod reflections;
mod seams;
mod shadows;
mod shards;
mod skips;
mod sparse;
mod stress;
mod threejs;
mod unwrap;
