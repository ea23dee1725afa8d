//! # bake — radiosity lightmaps for glTF 2.0 scenes
//!
//! `bake in.gltf --out baked/` reads a scene, gives every triangle primitive lightmap UVs, turns
//! every lightmap texel into a radiosity element, computes form factors by ray-cast hemicubes over
//! a BVH, solves B = E + ρ·F·B in R, G and B, and writes the scene back with one EXR lightmap per
//! material.
//!
//! ## Pipeline (one module per stage, plain data between them)
//!
//! `bake::bake` runs the stages in this order (`bake_stages` in `src/bake/mod.rs`), each a
//! function that takes the previous stages' output and returns its own; `src/bake/` holds their
//! glue (`stages.rs` up to the solve, `maps.rs` after it), the cache's and the shards' use for a
//! bake (`memo.rs`), the energy audit (`audit.rs`), `report.json`'s assembly (`summary.rs`) and the
//! output folder (`output.rs`). Every stage reads its knobs from [`settings`].
//!
//! | stage | module | in → out |
//! |---|---|---|
//! | load | [`scene`] with [`decode`] | glTF file (meshopt, Draco, KTX2 and WebP decoded) → world-space triangles per node instance, Lambertian materials, only the textures a bake reads |
//! | plan | [`plan`], [`groups`], [`direction`] | scene + settings → which effects to simulate, each with its reason |
//! | cache | [`cache`] | scene + settings → the key of what the rows depend on; the unwrap, texels and rows a bake of the same key kept |
//! | unwrap | [`unwrap`] with [`charts`], [`pack`] | instances → flat, curved (xatlas), strip and point charts → one filter-safe atlas per material (or shared pages, or the input's `TEXCOORD_1`) |
//! | texels | [`raster`] on [`texel`] | atlases → elements (exact texel/triangle clipping) and patches |
//! | BVH | [`trace`] | triangles → obvhs CWBVH; texels partly inside geometry relocated, covered ones marked |
//! | lights | [`lights`] | punctual lights × elements → direct irradiance, one shadow ray per texel and light |
//! | form factors | [`formfactor`] (hemicube casting, emitter sampling, interpolation) with [`hemicube`], [`rows`] | elements × hemicube rays → sparse rows F[element → patch]; rows kept between bakes are read through [`formfactor::memo::RowMemo`], which the cache implements |
//! | solve | [`solve`] | rows, E, ρ → radiosity B and irradiance H per element |
//! | light groups, directions | [`groups`], [`direction`] | rows, B → each group's H, the mean direction light arrives from |
//! | lightmap | [`lightmap`] | H per element → dilated images, EXR |
//! | report | [`report`] | what every stage returned → `report.json` (plain data) |
//! | write | [`export`], [`preview`] | images + document → `baked/`, written beside and moved into place at the end |
//!
//! A split bake's shards ([`mod@shard`]) run the stages up to the form factors and write their
//! rows; the merge reads them through the same cache layer.
//!
//! ## The house: floors
//!
//! Every module imports only modules on its own floor or below, and no two import each other
//! (tests/house.rs reads the source and checks both):
//!
//! | floor | modules | what lives there |
//! |---|---|---|
//! | 1 | `bake` | the orchestrator: the stages in order, the cache and shards for a bake, the audit, the report's assembly, the output folder |
//! | 2 | `shard`, `groups`, `direction`, `probes`, `report`, `export`, `preview` | split bakes, light groups, direction maps, irradiance probes, the report's data, the written document and pictures |
//! | 3 | `cache`, `solve` | the rows kept between bakes (implementing the form-factor pass's `RowMemo`); the radiosity solve |
//! | 4 | `formfactor` | hemicubes, emitter sampling, interpolation, the rows' record format |
//! | 5 | `lights`, `raster`, `trace`, `lightmap`, `sky`, `plan` | direct light, texels, the BVH, lightmap images, the sky, the plan |
//! | 6 | `unwrap`, `cut`, `charts`, `pack`, `xatlas` | lightmap UVs, and the contact cuts before them |
//! | 7 | `scene`, `decode`, `accessor`, `texture`, `compact` | the glTF file read |
//! | 8 | `settings`, `error`, `memory`, `rows`, `texel`, `hemicube`, `ktx2` | settings and presets, errors, the process's memory, the row encoding, texel and hemicube geometry, the KTX2 writer |
//!
//! ## Output contract
//!
//! * `baked/<stem>.gltf` + `<stem>.bin`, `baked/lightmaps/<material>.exr`, `baked/report.json`.
//! * Every baked primitive has lightmap UVs in `TEXCOORD_1` (glTF convention: (0,0) is the image's
//!   top-left corner, texel (col, row) has its centre at ((col+0.5)/W, (row+0.5)/H), EXR row 0 is the
//!   top row).
//! * Every baked material has `extensions.MOZ_lightmap = {index, texCoord, intensity: 1}`, listed
//!   in `extensionsUsed` only; the texture's image is the EXR by relative `uri`, no `mimeType`.
//! * EXR values are linear irradiance H (W/m² for emitted radiance in W/(m²·sr)): exitance of an
//!   emitter is π·L with L = emissiveFactor × emissiveStrength.
//!
//! The README is for users; what follows is the long form (from `src/method.md`).
//!
#![doc = include_str!("method.md")]
#![deny(missing_docs)]
#![warn(clippy::too_many_lines)]

pub mod accessor;
pub mod cache;
pub mod charts;
pub mod compact;
pub mod cut;
pub mod decode;
pub mod direction;
mod error;
pub mod export;
pub mod formfactor;
pub mod groups;
pub mod hemicube;
pub mod ktx2;
pub mod lightmap;
pub mod lights;
pub mod memory;
pub mod pack;
pub mod plan;
pub mod preview;
pub mod probes;
pub mod raster;
pub mod report;
pub mod rows;
pub mod scene;
pub mod settings;
pub mod shard;
pub mod sky;
pub mod solve;
pub mod texel;
pub mod texture;
pub mod trace;
pub mod unwrap;
mod xatlas;

mod bake;
pub use bake::{
    bake, bake_in_memory, bake_in_memory_with, bake_with, filled_texels, form_factor_settings, load_scene,
    load_scene_for, load_scene_with, prepare, shard, Baked, Observer,
};
pub use error::Error;
pub use settings::{
    level_hemicube, level_interpolation, level_refine_hemicube, EmitterSampling, Interpolation, Knobs, Quality,
    Settings, Units,
};
