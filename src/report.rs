//! `report.json`: what the bake did, what it cost, and where the energy went.

use serde::Serialize;

/// Seconds per stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Timings {
    /// Reading and decoding the glTF.
    pub load: f64,
    /// Lightmap UVs (with a bake cache, reading it too: on a hit, reading it is the whole stage).
    pub unwrap: f64,
    /// Rasterizing texels into elements.
    pub texels: f64,
    /// Building the BVH.
    pub bvh: f64,
    /// Shadow rays towards punctual lights.
    pub lights: f64,
    /// Casting hemicubes.
    pub form_factors: f64,
    /// The radiosity solve.
    pub solve: f64,
    /// With `--light-groups`, every group's solve (its direct light and the full solve's steps).
    pub light_groups: f64,
    /// The direction maps' gather (see [`crate::direction`]).
    pub directions: f64,
    /// Lightmaps, glTF and report.
    pub write: f64,
    /// preview.png and lightmaps.png (part of `write`).
    pub preview: f64,
}

/// Peak resident memory (VmHWM, MiB) of the process when each stage ended: the stage where the
/// figure jumps is the one that holds the memory. None where /proc does not tell it.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StagePeaks {
    /// After loading.
    pub load: Option<f64>,
    /// After unwrapping.
    pub unwrap: Option<f64>,
    /// After rasterizing texels.
    pub texels: Option<f64>,
    /// After the BVH and texel visibility.
    pub bvh: Option<f64>,
    /// After the punctual lights' shadow rays.
    pub lights: Option<f64>,
    /// After the form-factor pass.
    pub form_factors: Option<f64>,
    /// After the solve.
    pub solve: Option<f64>,
    /// After the light groups' solves.
    pub light_groups: Option<f64>,
    /// After the direction maps' gather.
    pub directions: Option<f64>,
    /// After writing (the bake's whole peak).
    pub write: Option<f64>,
}

/// The pictures written beside the bake.
#[derive(Clone, Debug, Serialize)]
pub struct Pictures {
    /// `preview.png`, absent with `--no-preview`.
    pub preview: Option<PreviewReport>,
    /// `lightmaps.png`: the contact sheet.
    pub sheet: SheetReport,
}

/// How `preview.png` was made: enough to render the same picture elsewhere.
#[derive(Clone, Debug, Serialize)]
pub struct PreviewReport {
    /// File, relative to the output folder.
    pub file: String,
    /// Camera.
    pub view: crate::preview::View,
    /// Linear radiance × exposure is what was clipped to [0, 1] and sRGB encoded.
    pub exposure: f32,
    /// Mean of the picture's 8-bit values over all pixels and channels.
    pub mean_value: f64,
    /// Where the picture shows the lighting alone (every surface one grey), why.
    pub lighting_only: Option<String>,
}

/// The contact sheet.
#[derive(Clone, Debug, Serialize)]
pub struct SheetReport {
    /// File, relative to the output folder.
    pub file: String,
    /// Irradiance × exposure is what was encoded.
    pub exposure: f32,
    /// Where each lightmap sits, in material order.
    pub tiles: Vec<crate::preview::Tile>,
}

/// The web-ready variant (`--web`).
#[derive(Clone, Debug, Serialize)]
pub struct WebReport {
    /// The variant's glTF, relative to the output folder.
    pub file: String,
    /// Per lightmap: the PNG and its MOZ_lightmap intensity (sRGB-decoded texel × intensity =
    /// irradiance).
    pub lightmaps: Vec<(String, f64)>,
}

/// The energy audit, in lumens when lengths are metres, emission is luminance (cd/m²) and lights
/// are in candela and lux (the glTF units).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Energy {
    /// Σ E·A over emitters, per channel.
    pub emitted: [f64; 3],
    /// Σ (sky irradiance)·A: power arriving from the sky, per channel.
    pub sky: [f64; 3],
    /// Σ (direct irradiance from punctual lights)·A: the lights' power that lands on surfaces.
    pub lights: [f64; 3],
    /// Σ (1 − ρ − τ)·H·A: absorbed by surfaces (τ the transmittance of a surface that lets light
    /// through, KHR_materials_transmission).
    pub absorbed: [f64; 3],
    /// Σ B·A·(escaping fraction): left the scene.
    pub escaped: [f64; 3],
    /// Σ B·A·(fraction onto back faces of single-sided surfaces): absorbed there.
    pub absorbed_back_faces: [f64; 3],
    /// Σ τ·(sky and punctual-light irradiance)·A over surfaces that let light through: the part of
    /// the sky's and the lights' power that such a surface passes on, counted again in `sky` and
    /// `lights` where it lands behind it (light from emitters and other surfaces passes on
    /// uncounted: it is counted once, where it lands). Zero without transmissive surfaces.
    pub passed_on: [f64; 3],
    /// |emitted + sky + lights − absorbed − escaped − back faces − passed on| / (emitted + sky +
    /// lights), over all channels, with every texel whose shading normal leaves its face by more
    /// than [`SHADING_TILT_DEGREES`] counted by its gather along its face (see `shading_normals`;
    /// the same as the lightmaps' own balance where no shading normal does).
    pub balance_error: f64,
    /// What shading normals that leave their faces add to or take from the light, where some do
    /// (absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shading_normals: Option<ShadingNormals>,
}

/// Tilt of a texel's shading normal from its face normal beyond which the audit also gathers
/// it along its face (see [`ShadingNormals`]).
pub const SHADING_TILT_DEGREES: f32 = 1.0;

/// The part of the energy audit's imbalance that shading normals make. A texel gathers its light
/// on a hemicube turned to its interpolated normal, which is what a renderer shades it with; but
/// light exchange is reciprocal only between the surfaces' own hemispheres, so a shading normal
/// that leaves its face changes the light where it tilts. The audit gathers each such texel once
/// more along its face, from the very radiosities the solve found, and splits the imbalance: what
/// the faces' own gathers leave (`balance_error`, the bake's error), what the tilt changes in the
/// light the texels gather (`gathered_share`: what their lightmap texels hold more or less, a
/// property of the input's normals) and what it changes in how much of the texels' own light the
/// audit counts as leaving the scene through their tilted hemicubes (`escaped_share`: bookkeeping
/// only, for their light reaches other surfaces through those surfaces' gathers).
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct ShadingNormals {
    /// Texels tilted by more than [`SHADING_TILT_DEGREES`].
    pub texels: usize,
    /// Of them, those gathered along their face as well: all of them, or where they are many an
    /// even sample from which their sums are estimated (see `share_error`).
    pub gathered: usize,
    /// Their largest tilt, in degrees.
    pub max_tilt_degrees: f64,
    /// Σ over the tilted texels of (1 − τ)·A·(light gathered under the shading normal − along the
    /// face), over all channels, / (emitted + sky + lights): positive where the shading normals
    /// give the lightmaps more light than the faces receive.
    pub gathered_share: f64,
    /// Σ over them of B·A·(share of the shading hemicube that lands on mapped surface − of the
    /// face's), / power in: positive where the tilted hemicubes see less of the way out.
    pub escaped_share: f64,
    /// The standard error of the two shares' sum (0 where every tilted texel was gathered).
    pub share_error: f64,
    /// The audit with every texel's own hemicube, shading normals and all: |imbalance| / power
    /// in (`balance_error` and the two shares make it up).
    pub balance_error_as_shaded: f64,
}

/// Per-material lightmap figures.
#[derive(Clone, Debug, Serialize)]
pub struct MaterialReport {
    /// Material name.
    pub name: String,
    /// glTF material index (null for the default material, which the output adds).
    pub gltf_index: Option<usize>,
    /// Lightmap file, relative to the output folder.
    pub lightmap: String,
    /// Direction map file (see [`crate::direction`]), where the material has one.
    pub direction: Option<String>,
    /// Shadow mask file (see [`crate::lights::shadowmask`]), where the material has one.
    pub shadowmask: Option<String>,
    /// Image size.
    pub width: u32,
    /// Image size.
    pub height: u32,
    /// TEXCOORD set holding the lightmap UVs.
    pub tex_coord: usize,
    /// Whether the input's own TEXCOORD_1 was kept.
    pub kept_existing_uvs: bool,
    /// Why existing UVs were not kept, if present.
    pub unwrap_note: Option<String>,
    /// The new unwrap's charts and density for this material, with its page's utilization (null
    /// when the UVs were kept).
    pub atlas: Option<crate::unwrap::AtlasStats>,
    /// Texels covered by surface.
    pub texels: usize,
    /// Surface area (world units²).
    pub area: f64,
    /// Σ over the lightmap's covered texels, per channel (what an image viewer sums; texels that
    /// sample inside geometry hold their neighbours' fill).
    pub texel_sum: [f64; 3],
    /// Σ H·A over covered texels, per channel: the texel energy sum (incident power).
    pub energy: [f64; 3],
}

/// One lightmap image and the materials that read it.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PageReport {
    /// Lightmap file, relative to the output folder.
    pub lightmap: String,
    /// Direction map file (see [`crate::direction`]), where the material has one.
    pub direction: Option<String>,
    /// Shadow mask file (see [`crate::lights::shadowmask`]), where the material has one.
    pub shadowmask: Option<String>,
    /// Image size.
    pub width: u32,
    /// Image size.
    pub height: u32,
    /// Names of the materials whose `MOZ_lightmap` names this image.
    pub materials: Vec<String>,
    /// Whether it holds the input's own TEXCOORD_1 layout.
    pub kept_existing_uvs: bool,
    /// Charts and utilization over the whole page (null when the UVs were kept).
    pub atlas: Option<crate::unwrap::AtlasStats>,
}

/// The solver's outcome.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SolverReport {
    /// Sweeps (sparse matrix–vector products) run.
    pub sweeps: u32,
    /// Relative change in radiosity power of the last sweep.
    pub last_change: f64,
    /// Estimated remaining relative error.
    pub residual: f64,
    /// Whether the tolerance was reached.
    pub converged: bool,
}

/// What ran, counted: tests check that a bake does no work its scene does not call for.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Counters {
    /// Rays cast by hemicubes (the form-factor pass).
    pub hemicube_rays: u64,
    /// Shadow rays towards punctual lights.
    pub shadow_rays: u64,
    /// Hemicube rays cast again after the solve for the direction maps (see [`crate::direction`]).
    pub direction_rays: u64,
    /// Shadow rays towards directly sampled emitter texels (the form-factor pass).
    pub emitter_rays: u64,
    /// Images decoded (base colour and emissive textures that a bake reads).
    pub textures_decoded: usize,
    /// Solver sweeps (gathers over the form factors).
    pub solver_sweeps: u32,
    /// Sweeps after the first gather: the bounces.
    pub bounce_sweeps: u32,
    /// Alpha tests (hits on MASK triangles looked up in their base colour alpha).
    pub alpha_tests: u64,
}

/// The whole report.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// bake's version.
    pub version: String,
    /// Input file.
    pub input: String,
    /// Settings used.
    pub settings: serde_json::Value,
    /// Triangles in the scene (all instances).
    pub triangles: usize,
    /// Triangle primitives per node.
    pub instances: usize,
    /// Texel density used (texels per world unit).
    pub texels_per_unit: f32,
    /// Whether the scene is of a level's scale (over 4096 m² of surface in more than 4096
    /// triangles): it casts the preset's level hemicube at any budget (see
    /// `unwrap::is_level_scale`).
    pub level: bool,
    /// Hemicube resolution the gather used (the preset's, capped in a level; see
    /// `Settings::level_hemicube`).
    pub hemicube_resolution: u32,
    /// Hemicube resolution interpolation's refinement cast with (see
    /// `Settings::refine_hemicube_for`; `hemicube_resolution` where every texel cast that).
    pub refine_hemicube_resolution: u32,
    /// The hemicube interpolation the gather used (the preset's, or in a level its level
    /// interpolation; see `Settings::interpolation_for`).
    pub interpolation: crate::settings::Interpolation,
    /// Radiosity elements (covered texels).
    pub elements: usize,
    /// Patches.
    pub patches: usize,
    /// Non-zero form factors kept.
    pub form_factors: usize,
    /// What the form-factor rows take, and whether a memory limit left some out.
    pub rows: RowsReport,
    /// Whether the form-factor rows came from the bake cache, and why (see [`crate::cache`]).
    pub cache: CacheReport,
    /// How emissive surfaces are gathered: by shadow rays to their texels or through the hemicube.
    pub emitters: EmittersReport,
    /// Hemicube rays cast.
    pub rays: u64,
    /// Fraction of all hemicube weight that escaped the scene (area-weighted).
    pub escaped_fraction: f64,
    /// Seconds per stage.
    pub timings: Timings,
    /// Peak memory after each stage.
    pub stage_peak_mib: StagePeaks,
    /// Solver outcome.
    pub solver: SolverReport,
    /// Energy audit.
    pub energy: Energy,
    /// What the lightmap texels hold (irradiance, or radiance = irradiance/π).
    pub units: crate::settings::Units,
    /// What the scene called for, and what ran.
    pub plan: crate::plan::Plan,
    /// Work done.
    pub counters: Counters,
    /// Per material.
    pub materials: Vec<MaterialReport>,
    /// Per lightmap image: one per material, or with `--atlas shared` the pages and the materials
    /// on each.
    pub pages: Vec<PageReport>,
    /// Peak resident memory of the process in MiB (Linux: VmHWM when the bake finished; None
    /// elsewhere).
    pub peak_memory_mib: Option<f64>,
    /// preview.png and lightmaps.png (filled in when the bake is written).
    pub pictures: Option<Pictures>,
    /// The web-ready variant, with `--web`.
    pub web: Option<WebReport>,
    /// Irradiance probes, where any were asked for (`--probes`, nodes with `extras.bake`
    /// `"probe"`); written to `probes.json`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub probes: Option<ProbesReport>,
    /// With `--light-groups`: each group, what it holds and its lightmap files (see
    /// [`crate::groups`]).
    pub light_groups: Vec<LightGroupReport>,
    /// Every `KHR_lights_punctual` light as placed, how it was baked and why, and its shadow-mask
    /// channel (see [`crate::lights::bake_modes`]).
    pub lights: Vec<crate::lights::LightMode>,
    /// What the user must act on: reflectance at or above 1 (clamped), an unconverged solve, a
    /// texture or primitive that could not be read, a cache not written, a peak over
    /// `--max-memory`.
    pub warnings: Vec<String>,
    /// What the bake did about conditions expected in a correct scene (texels under standing
    /// objects, filled from their neighbours, under coplanar duplicates): information only.
    pub notes: Vec<String>,
}

/// How emissive surfaces are gathered.
#[derive(Clone, Debug, Default, Serialize)]
pub struct EmittersReport {
    /// Emitting patches sampled by shadow rays.
    pub sampled_patches: usize,
    /// Their texels: shadow rays per receiving texel.
    pub sampled_texels: usize,
    /// The decision in one line.
    pub decision: String,
}

/// One light group in the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LightGroupReport {
    /// Its name, as in its file names.
    pub name: String,
    /// What it holds: `light <name>`, `material <name>`, `sky`.
    pub sources: Vec<String>,
    /// Its lightmaps, one per page (`lightmaps/<material>.<name>.exr`).
    pub files: Vec<String>,
}

/// The bake cache: `state` is "hit" (its key matched: rows read instead of cast), "miss" (none,
/// or stale, foreign, truncated or corrupt: rebuilt) or "off"; `why` says which in one line;
/// `bytes` is what the cache written for the next bake takes.
#[derive(Clone, Debug, Default, Serialize)]
pub struct CacheReport {
    /// "hit", "miss" or "off".
    pub state: String,
    /// Why, in one line.
    pub why: String,
    /// Bytes of the cache written (0 when none is).
    pub bytes: u64,
}

/// The form-factor rows' memory.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RowsReport {
    /// Elements whose rows are kept.
    pub kept: usize,
    /// Elements whose rows were left out under --max-memory and are cast again at every sweep.
    pub recast: usize,
    /// Elements that cast no hemicube of their own (--interpolate).
    pub interpolated: usize,
    /// MiB the kept rows take.
    pub mib: f64,
    /// MiB the kept rows took decoded for the sweeps (none where they were read encoded).
    pub decoded_mib: Option<f64>,
    /// MiB the rows were allowed under --max-memory (after what else the bake holds).
    pub budget_mib: Option<f64>,
    /// The decision in one line.
    pub decision: String,
}

/// What the probes stage did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ProbesReport {
    /// Probes written to `probes.json`.
    pub count: usize,
    /// The grid's spacing (world units), where there is a grid.
    pub spacing: Option<f32>,
    /// How the spacing was chosen.
    pub rule: String,
    /// Grid nodes dropped: inside geometry at every try.
    pub dropped: usize,
    /// Grid probes moved a quarter of the spacing off geometry.
    pub moved: usize,
    /// Probes asked for by nodes (`extras.bake` `"probe"`).
    pub from_nodes: usize,
    /// Those nodes whose probe is inside geometry (kept where they are).
    pub nodes_inside: Vec<usize>,
    /// Rays cast, shadow rays included.
    pub rays: u64,
    /// Seconds the gather took.
    pub seconds: f64,
}
