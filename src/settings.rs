//! Everything a bake can be told, at the bottom of the house: [`Settings`] and the stage settings
//! it is made of (plain data every stage imports downward), the quality presets and the rules a
//! level's scale adds to them. Nothing here computes a bake; the stages read what they need.

use std::path::PathBuf;

/// Everything a bake can be told.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Settings {
    /// Lightmap sizing.
    pub unwrap: UnwrapSettings,
    /// Hemicube top-face resolution (rays per element: 3·N²).
    pub hemicube_resolution: u32,
    /// At most this hemicube resolution in a level (see [`crate::unwrap::is_level_scale`]), whose error is its
    /// texels' footprint rather than the hemicube's (on the shared level pandora, 12 instead of 16
    /// casts 57 % of the rays for 0.7 % more error at production density, 2 % at the default).
    /// The presets set three quarters of their hemicube; `None` (the CLI's explicit `--hemicube`)
    /// keeps `hemicube_resolution` everywhere.
    pub level_hemicube: Option<u32>,
    /// The hemicube resolution of the texels interpolation's refinement casts (every round after
    /// the first lattice's corners and the texels that never interpolate); `None`: the gathering
    /// hemicube's, or in a level whose hemicube the preset set, [`level_refine_hemicube`] of it
    /// ([`Settings::refine_hemicube_for`]).
    pub refine_hemicube: Option<u32>,
    /// Patch side in texels (elements receive, patches send).
    pub patch_size: u32,
    /// Solver.
    pub solve: SolveSettings,
    /// Dilation passes around charts.
    pub dilate: u32,
    /// Ray origin offset as a fraction of the scene's diagonal.
    pub ray_offset: f32,
    /// Per-texel hemicube rotation (see `FormFactorSettings::rotate`).
    pub rotate_hemicubes: bool,
    /// Under a sky, the hemicube cells beside the sky's outline (their neighbours hold both
    /// escaping and blocked rays) are cast again as this many × this many parts (0 or 1: never; see
    /// [`crate::hemicube::Outline`]).
    pub sky_outline: u32,
    /// With the sky's outline and interpolation: a texel also casts at their parts the cells
    /// through which the first lattice's texels beside it saw both the sky and a surface
    /// (openings narrower than a cell; see the form-factor module's slivers).
    pub sky_slivers: bool,
    /// Uniform sky radiance seen by rays that escape the scene (zero: no sky, glTF has none).
    pub sky: [f32; 3],
    /// An equirectangular EXR sky instead of the uniform one (see [`crate::sky`]).
    pub sky_map: Option<PathBuf>,
    /// Write `<stem>.glb` instead of `<stem>.gltf` + `.bin` (lightmaps stay EXR files beside it).
    pub glb: bool,
    /// What the lightmap texels hold.
    pub units: Units,
    /// Write `preview.png`.
    pub preview: bool,
    /// Width of `preview.png` in pixels (the height follows the camera's aspect ratio).
    pub preview_width: u32,
    /// Also write `<stem>.web.gltf` with 8-bit PNG lightmaps.
    pub web: bool,
    /// The preset the knobs came from (explicit flags may have changed some).
    pub quality: Quality,
    /// Which materials also get a direction map (see [`crate::direction`]).
    pub directional: Directional,
    /// Measure what the direction encodings lose ([`crate::direction::study`]) at shading
    /// normals tilted [`crate::direction::STUDY_TILTS`], into `Baked::direction_study` (the
    /// bench's `--direction-encodings`; not a CLI flag, and no output changes).
    #[serde(skip)]
    pub direction_study: bool,
    /// The most the kept rows may take decoded for the sweeps ([`crate::formfactor::Rows::decode`];
    /// [`DECODED_ROWS_MAX`]; not a CLI flag: the same bits either way, only faster).
    #[serde(skip)]
    pub decoded_rows_max: usize,
    /// Peak memory limit in MiB: form-factor rows beyond it are not kept but cast again at every
    /// sweep through the same encoding (slower, bit-identical lightmaps).
    pub max_memory: Option<u64>,
    /// Hemicube interpolation threshold (0: every texel casts its own; see
    /// [`crate::formfactor::Interpolate`]).
    pub interpolate: f32,
    /// The coarsest interpolation cells' side in texels (see [`crate::formfactor::Interpolate`]).
    pub interpolate_stride: u32,
    /// A level's interpolation, where it departs from `interpolate` and `interpolate_stride` (see
    /// [`Settings::interpolation_for`]): the presets set [`level_interpolation`]; `None` (the
    /// CLI's explicit `--interpolate` or `--interpolate-stride`) keeps theirs everywhere.
    pub level_interpolation: Option<Interpolation>,
    /// Whether small emitters are gathered by shadow rays (see [`crate::formfactor::EmitterSampling`]).
    pub emitter_sampling: EmitterSampling,
    /// Where the form-factor rows are kept between bakes (see [`crate::cache`]).
    pub cache: Location,
    /// Also bake one lightmap set per light group (see [`crate::groups`]).
    pub light_groups: bool,
    /// What a `KHR_lights_punctual` light whose `extras.bake` says nothing bakes (see
    /// [`crate::lights::bake_modes`]).
    pub lights_bake: LightBake,
    /// Also write a shadow mask for up to four lights baked `indirect` (see
    /// [`crate::lights::shadowmask`]).
    pub shadowmask: bool,
    /// Irradiance probes for what moves through the baked light (see [`crate::probes`]).
    pub probes: ProbeSpacing,
    /// A bake split across machines: this run's part (see [`mod@crate::shard`]). Left out of the
    /// report: a merged bake's is the same as one bake's.
    #[serde(skip)]
    pub split: Option<Split>,
}

/// How emissive surfaces are gathered.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum EmitterSampling {
    /// By a shadow ray to each emitter texel where they are few (no more than a hemicube's rays or
    /// 2048, whichever is more, and an eighth of all texels), through the hemicube otherwise.
    #[default]
    Auto,
    /// Always through the hemicube.
    Off,
}

/// A quality preset: the knobs that trade accuracy for time, set together (see tools/curve/README.md's
/// accuracy–time curve, which the presets are chosen from).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Quality {
    /// A quick look.
    Draft,
    /// The default.
    #[default]
    Medium,
    /// Final bakes.
    High,
    /// Reference-grade.
    Ultra,
}

/// The knobs a preset sets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Knobs {
    /// Lightmap texels for the whole scene.
    pub texel_budget: u32,
    /// Hemicube resolution.
    pub hemicube: u32,
    /// Patch side in texels.
    pub patch_size: u32,
    /// Solver tolerance.
    pub tolerance: f64,
    /// Hemicube interpolation threshold (0: off).
    pub interpolate: f32,
}

impl Quality {
    /// The knobs of this preset.
    pub fn knobs(self) -> Knobs {
        let k = |texel_budget, hemicube, patch_size, tolerance, interpolate| Knobs {
            texel_budget,
            hemicube,
            patch_size,
            tolerance,
            interpolate,
        };
        match self {
            // With small emitters sampled directly, the error is the texel density's: the presets
            // spend on texels, and a coarse hemicube carries the smooth indirect light.
            Quality::Draft => k(2048, 16, 4, 1e-3, 0.3),
            Quality::Medium => k(16384, 16, 4, 1e-4, 0.1),
            Quality::High => k(32768, 24, 4, 1e-4, 0.1),
            Quality::Ultra => k(65536, 24, 4, 1e-5, 0.1),
        }
    }

    /// Settings at this quality, everything else at its default.
    pub fn settings(self) -> Settings {
        let mut s = Settings::default();
        let k = self.knobs();
        s.unwrap.texel_budget = k.texel_budget;
        s.unwrap.level_density = Some(level_density(k.texel_budget));
        s.hemicube_resolution = k.hemicube;
        s.level_hemicube = Some(level_hemicube(k.hemicube));
        s.patch_size = k.patch_size;
        s.solve.tolerance = k.tolerance;
        s.interpolate = k.interpolate;
        s.level_interpolation = Some(level_interpolation(k.interpolate, s.interpolate_stride));
        s.quality = self;
        s
    }
}

/// A preset's hemicube in a level: three quarters of `hemicube`, even (16 → 12, 24 → 18).
pub fn level_hemicube(hemicube: u32) -> u32 {
    (hemicube * 3 / 4).div_ceil(2) * 2
}

/// The hemicube a level's refinement casts with, under its gathering hemicube `hemicube`: five
/// sixths of it, even (12 → 10, 18 → 16). The first lattice's corners anchor every texel
/// interpolated between them, so their quadrature error spreads over a cell; a refinement texel
/// casts where a cell failed and serves itself and its smallest cell. On the shared level pandora
/// at production density (1.28 M texels, hemicube 12) the refinement at 10 casts 156 M rays
/// instead of 186 M for 4.65 % error instead of 4.57 %, where hemicube 10 everywhere casts 132 M
/// for 5.04 % and the refinement at 8 the same 131 M for 4.87 % (crate docs, "A level's
/// refinement hemicube").
pub fn level_refine_hemicube(hemicube: u32) -> u32 {
    (hemicube * 5 / 6).div_ceil(2) * 2
}

/// Hemicube interpolation's two knobs (see [`crate::formfactor::Interpolate`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Interpolation {
    /// Largest relative spread of a cell's corners at which its texels are interpolated (0: none).
    pub spread: f32,
    /// The coarsest cells' side in texels.
    pub stride: u32,
}

/// A preset's interpolation in a level: `LEVEL_SPREAD` times its spread on cells twice as wide
/// (interpolation off stays off). A level's error is its texels' footprint, and its light varies
/// slowly over most of a wall: on the shared level pandora at production density (3.9 texels per
/// metre) this casts 186 M rays instead of the preset's 387 M for 4.60 % error instead of 4.47 %
/// (crate docs, "A level's interpolation").
pub fn level_interpolation(spread: f32, stride: u32) -> Interpolation {
    if spread <= 0.0 {
        return Interpolation { spread, stride };
    }
    Interpolation { spread: spread * LEVEL_SPREAD, stride: stride * 2 }
}

/// How many times the preset's interpolation spread a level takes (see [`level_interpolation`]).
const LEVEL_SPREAD: f32 = 2.5;

impl Settings {
    /// Whether some sky shines: a uniform radiance above zero, or a sky map.
    pub fn has_sky(&self) -> bool {
        self.sky.iter().any(|&x| x > 0.0) || self.sky_map.is_some()
    }

    /// The interpolation a scene is gathered with: `interpolate` and `interpolate_stride`, or
    /// `level_interpolation` where the scene is a level.
    pub fn interpolation_for(&self, level: bool) -> Interpolation {
        match self.level_interpolation {
            Some(l) if level => l,
            _ => Interpolation { spread: self.interpolate, stride: self.interpolate_stride },
        }
    }

    /// The hemicube resolution a scene is gathered with: `hemicube_resolution`, capped by
    /// `level_hemicube` where the scene is a level.
    pub fn hemicube_for(&self, level: bool) -> u32 {
        match self.level_hemicube {
            Some(cap) if level => self.hemicube_resolution.min(cap),
            _ => self.hemicube_resolution,
        }
    }

    /// Whether the preview shades normal-mapped materials with their direction maps (and the
    /// loader decodes the normal maps for it).
    pub fn shades_normal_maps(&self) -> bool {
        self.preview && self.directional != Directional::Off
    }

    /// The hemicube resolution interpolation's refinement casts with: `refine_hemicube`, or in a
    /// level whose hemicube the preset set [`level_refine_hemicube`] of its hemicube, or the
    /// gathering hemicube's.
    pub fn refine_hemicube_for(&self, level: bool) -> u32 {
        match (self.refine_hemicube, self.level_hemicube) {
            (Some(r), _) => r,
            (None, Some(_)) if level => level_refine_hemicube(self.hemicube_for(level)),
            _ => self.hemicube_for(level),
        }
    }
}

/// What a lightmap texel holds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    /// Irradiance H (lux): three.js and Hubs read `MOZ_lightmap` this way (intensity 1).
    #[default]
    Irradiance,
    /// H/π, the outgoing radiance of a white surface: Bevy's `Lightmap`, Blender bakes
    /// (`MOZ_lightmap` intensity π, so irradiance readers still get H).
    Radiance,
}

impl Units {
    /// Texel × intensity = irradiance.
    pub fn intensity(self) -> f64 {
        match self {
            Units::Irradiance => 1.0,
            Units::Radiance => std::f64::consts::PI,
        }
    }
}

impl Default for Settings {
    fn default() -> Self {
        let Knobs { texel_budget, hemicube: hemicube_resolution, patch_size, tolerance, interpolate } =
            Quality::Medium.knobs();
        Settings {
            unwrap: UnwrapSettings {
                texel_budget,
                texels_per_unit: None,
                level_density: Some(level_density(texel_budget)),
                max_resolution: 1024,
                padding: 0,
                mode: UnwrapMode::Auto,
                atlas: AtlasMode::PerMaterial,
                contact_cuts: ContactCuts::Feet,
            },
            hemicube_resolution,
            level_hemicube: Some(level_hemicube(hemicube_resolution)),
            refine_hemicube: None,
            patch_size,
            solve: SolveSettings { tolerance, max_sweeps: 10_000 },
            dilate: 4,
            ray_offset: 1e-5,
            rotate_hemicubes: true,
            sky_outline: SKY_OUTLINE,
            sky_slivers: true,
            glb: false,
            sky: [0.0; 3],
            sky_map: None,
            units: Units::Irradiance,
            preview: true,
            preview_width: 640,
            web: false,
            quality: Quality::Medium,
            max_memory: None,
            interpolate,
            interpolate_stride: 2,
            level_interpolation: Some(level_interpolation(interpolate, 2)),
            emitter_sampling: EmitterSampling::Auto,
            cache: Location::Beside,
            light_groups: false,
            lights_bake: LightBake::All,
            shadowmask: false,
            probes: ProbeSpacing::Off,
            directional: Directional::Auto,
            direction_study: false,
            decoded_rows_max: DECODED_ROWS_MAX,
            split: None,
        }
    }
}

/// The default [`Settings::sky_outline`]: 2 × 2 parts per cell. On the shared level pandora under
/// `--sky 1` it casts 24 % more rays, takes 15 % more time and brings the texels' p95 error against
/// a converged bake from 11.5 % to 9.9 % (3 × 3: 37 % more time for 9.6 %); see tools/curve/README.md.
pub const SKY_OUTLINE: u32 = 2;

/// The most the kept rows may take decoded for the sweeps by default ([`crate::formfactor::Rows::decode`]):
/// a small bake's (the Cornell box's 12.5 MiB) are, a level's (pandora's 378 MiB) stay encoded.
pub const DECODED_ROWS_MAX: usize = 64 << 20;

// ---- The stages' own settings (each stage re-exports its own). ----

/// How to decide between existing lightmap UVs and a new unwrap.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum UnwrapMode {
    /// Keep a valid existing TEXCOORD_1, unwrap otherwise.
    Auto,
    /// Always compute new lightmap UVs.
    Always,
}

/// Which materials share a lightmap image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum AtlasMode {
    /// One lightmap per material (the output contract's default).
    #[default]
    PerMaterial,
    /// All materials' charts packed together into as few pages as `max_resolution` allows; a
    /// material never spans two pages (its `MOZ_lightmap` names one texture). A material whose
    /// own TEXCOORD_1 is kept keeps a page of its own.
    Shared,
}

/// Atlas sizing knobs.
#[derive(Clone, Debug, serde::Serialize)]
pub struct UnwrapSettings {
    /// Total lightmap texels to spread over the scene's surface (ignored when `texels_per_unit` is set).
    pub texel_budget: u32,
    /// Fixed texel density (texels per world unit); overrides the budget.
    pub texels_per_unit: Option<f32>,
    /// The density (texels per metre) a scene of a level's scale gets instead of the budget spread
    /// over its surface (see [`crate::unwrap::default_density`]): the presets set [`level_density`] of their
    /// budget; `None` (the CLI's explicit `--texel-budget`) spreads the budget over a level too.
    pub level_density: Option<f32>,
    /// Largest atlas side in texels.
    pub max_resolution: u32,
    /// Empty texels kept between charts (bilinear filtering reads one texel around a chart).
    pub padding: u32,
    /// Keep or replace existing TEXCOORD_1.
    pub mode: UnwrapMode,
    /// One lightmap per material, or shared pages.
    pub atlas: AtlasMode,
    /// Whether triangles are cut along the lines where other surfaces stand on them before the
    /// unwrap ([`crate::cut`]), so that a floor's lightmap does not run under a wall.
    pub contact_cuts: ContactCuts,
}

/// How far a floor is cut where walls stand on it ([`crate::cut`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ContactCuts {
    /// No cut: a floor's chart runs under its walls.
    Off,
    /// Along each wall's foot, and across openings up to [`crate::cut::BRIDGE`] texels wide: the
    /// two sides are charts of their own wherever the walls close round them.
    #[default]
    Feet,
    /// Also on along the foot's line through the floor's triangles wherever the two sides would
    /// still meet round a wall's end (a wide doorway, a free-standing wall): every room its own
    /// chart, at the price of seams across open floor where the line runs on.
    Through,
}

/// Where irradiance probes go ([`crate::probes`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ProbeSpacing {
    /// None on the grid (nodes whose `extras.bake` is `"probe"` still get one).
    #[default]
    Off,
    /// A grid at the spacing [`crate::probes::auto_spacing`] picks from the scene's size.
    Auto,
    /// A grid at this spacing (world units).
    Every(f32),
}

/// A level's density at the default budget (16,384 texels), texels per metre: 31 cm texels.
pub const LEVEL_DENSITY: f32 = 3.2;

/// The level density the presets set for their budget: [`LEVEL_DENSITY`] at 16,384 texels,
/// scaling as the square root of the budget (draft 2,048: 1.13; high 32,768: 4.53; ultra 65,536:
/// 6.4 texels per metre). At 3.2 texels per metre the shared level pandora's charts cover 1.27
/// times its surface × density² and its median chart holds 42 texels, the synthetic level's 1.29
/// and 18; at the 1.67 texels per metre that 16,384 × 12 texels gave pandora, 1.46 times and 16
/// (tools/README.md).
pub fn level_density(budget: u32) -> f32 {
    LEVEL_DENSITY * (budget as f32 / 16384.0).sqrt()
}

/// Solver knobs.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SolveSettings {
    /// Stop when the estimated remaining relative error in radiosity power is below this.
    pub tolerance: f64,
    /// Give up after this many sweeps (reported as not converged).
    pub max_sweeps: u32,
}

/// What the lightmaps hold of a punctual light: engines keep most lights realtime and want only
/// the light they bounce baked (Godot's "Dynamic", Unity's "Baked Indirect").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum LightBake {
    /// Its direct and its bounced light.
    #[default]
    All,
    /// Only the light its surfaces bounce: the engine draws its direct light.
    Indirect,
    /// Nothing of it: the engine draws it alone.
    None,
}

impl LightBake {
    /// The word `extras.bake` and `--lights-bake` use.
    pub fn word(self) -> &'static str {
        match self {
            LightBake::All => "all",
            LightBake::Indirect => "indirect",
            LightBake::None => "none",
        }
    }
}

/// Which materials get a direction map.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Directional {
    /// Materials with a normalTexture.
    #[default]
    Auto,
    /// Every material.
    On,
    /// None.
    Off,
}

/// How a bake split across machines takes part in the pass (see [`mod@crate::shard`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// Shard `index` (from 1) of `count`, casting its share of round `round`'s texels: every row
    /// of the rounds before is read from the shards of those rounds (the bake cache's memo).
    Shard {
        /// The round (from 0).
        round: u32,
        /// Which shard (from 1).
        index: u32,
        /// Of how many.
        count: u32,
    },
    /// The merge: every row of every round is read from the shards; none is cast.
    Merge,
    /// The split bake's first job: the front half (load, unwrap, texels, BVH) once, its unwrap and
    /// prepared texels written into the shards' folder for every shard and the merge to read;
    /// nothing is cast.
    Prepare,
}

/// Where the cache lives.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Location {
    /// `OUT/.cache/`, moved into place with the output.
    #[default]
    Beside,
    /// A folder of its own (`--cache DIR`), replaced in one step.
    Dir(PathBuf),
    /// No cache (`--no-cache`).
    Off,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::unwrap;

    #[test]
    fn a_level_casts_three_quarters_of_the_presets_hemicube_unless_one_is_set() {
        let medium = Quality::Medium.settings();
        assert_eq!((medium.hemicube_for(false), medium.hemicube_for(true)), (16, 12));
        assert_eq!(Settings::default().hemicube_for(true), 12);
        assert_eq!(Quality::High.settings().hemicube_for(true), 18);
        let explicit = Settings { hemicube_resolution: 24, level_hemicube: None, ..Settings::default() };
        assert_eq!(explicit.hemicube_for(true), 24);
        // A cap, not a setting: a coarser hemicube stays coarser.
        let coarse = Settings { hemicube_resolution: 8, ..Settings::default() };
        assert_eq!(coarse.hemicube_for(true), 8);
    }

    #[test]
    fn a_levels_refinement_casts_five_sixths_of_its_hemicube_unless_one_is_set() {
        let medium = Quality::Medium.settings();
        assert_eq!((medium.refine_hemicube_for(false), medium.refine_hemicube_for(true)), (16, 10));
        assert_eq!(Quality::High.settings().refine_hemicube_for(true), 16);
        // An explicit --hemicube holds everywhere, the refinement's included; an explicit
        // refinement hemicube holds in any scene.
        let explicit = Settings { hemicube_resolution: 12, level_hemicube: None, ..Settings::default() };
        assert_eq!(explicit.refine_hemicube_for(true), 12);
        let refine = Settings { refine_hemicube: Some(8), ..Settings::default() };
        assert_eq!((refine.refine_hemicube_for(false), refine.refine_hemicube_for(true)), (8, 8));
        // Never coarser than the smallest even hemicube.
        assert_eq!(level_refine_hemicube(2), 2);
    }

    #[test]
    fn a_level_interpolates_on_wider_cells_with_a_wider_spread_unless_one_is_set() {
        let medium = Quality::Medium.settings();
        let box_ = medium.interpolation_for(false);
        assert_eq!((box_.spread, box_.stride), (0.1, 2));
        let level = medium.interpolation_for(true);
        assert_eq!(level.stride, 4);
        assert!((level.spread - 0.1 * LEVEL_SPREAD).abs() < 1e-6, "{level:?}");
        // Draft's wider spread widens in a level too.
        assert!(Quality::Draft.settings().interpolation_for(true).spread > level.spread);
        // Interpolation off stays off in a level.
        let off =
            Settings { interpolate: 0.0, level_interpolation: Some(level_interpolation(0.0, 2)), ..medium.clone() };
        assert_eq!(off.interpolation_for(true).spread, 0.0);
        // An explicit spread or stride (the CLI clears the level's) holds everywhere.
        let explicit = Settings { interpolate: 0.05, level_interpolation: None, ..medium };
        assert_eq!(explicit.interpolation_for(true), Interpolation { spread: 0.05, stride: 2 });
    }

    #[test]
    fn a_level_gets_its_presets_level_density_unless_a_budget_is_given() {
        // Pandora: 71,000 m² in 60,694 triangles.
        let (area, triangles) = (71_000.0, 60_694);
        let density =
            |s: &Settings| unwrap::default_density(s.unwrap.texel_budget, s.unwrap.level_density, area, triangles);
        let medium = Quality::Medium.settings();
        assert_eq!(density(&medium), (unwrap::LEVEL_DENSITY, true));
        // Denser at higher presets, as the square root of their budgets.
        let (high, _) = density(&Quality::High.settings());
        assert!((high / unwrap::LEVEL_DENSITY - 2f32.sqrt()).abs() < 1e-5, "{high}");
        // An explicit budget (no level density) is spread over the surface; the scene is still
        // of a level's scale for its hemicube and interpolation.
        let (d, level) = unwrap::default_density(1_048_576, None, area, triangles);
        assert!(!level && (d as f64 - (1_048_576.0 / area).sqrt()).abs() < 1e-4);
        assert!(unwrap::is_level_scale(area, triangles));
        // A level past LEVEL_BUDGET_FACTOR budgets at its density spreads that many texels.
        let (d, _) = unwrap::default_density(16_384, Some(3.2), 1e7, 1_000_000);
        assert!(((d as f64).powi(2) * 1e7 / (unwrap::LEVEL_BUDGET_FACTOR * 16_384.0) - 1.0).abs() < 1e-4);
        // It never gets less than the budget spread over its surface.
        let (d, _) = unwrap::default_density(1 << 26, Some(3.2), area, triangles);
        assert!((d as f64 - ((1u64 << 26) as f64 / area).sqrt()).abs() < 1e-3);
        // A box (12 triangles) or a small dense object (under 4096 m²) is not of a level's scale.
        assert!(!unwrap::is_level_scale(1e6, 12) && !unwrap::is_level_scale(30.0, 100_000));
        assert!(!unwrap::default_density(16_384, Some(3.2), 30.0, 100_000).1);
    }
}
