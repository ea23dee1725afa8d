//! The stages after the solve: the light groups' and the direction maps' gathers, and the
//! lightmaps and direction maps made from what they return.

use super::stages::{sky_incident, Lighting};
use super::{Baked, GroupLightmaps, Observer};
use crate::formfactor::{self, FormFactorSettings, Rows};
use crate::lightmap::{self, Lightmap};
use crate::lights;
use crate::raster::Texels;
use crate::report::Report;
use crate::scene::Scene;
use crate::settings::Settings;
use crate::solve::Solution;
use crate::trace::Tracer;
use crate::unwrap::{self, Unwrap};
use glam::{DVec3, Vec3};

/// What the gathers after the solve read: the scene, its texels and rows, its light, the caster.
pub(super) struct Sources<'a, 'r> {
    pub(super) scene: &'a Scene,
    pub(super) texels: &'a Texels,
    pub(super) rows: &'r Rows,
    pub(super) light: &'a Lighting,
    pub(super) caster: &'a formfactor::Caster<'a>,
    /// Whether the hemicube gather ran.
    pub(super) gather: bool,
    /// The direct light.
    pub(super) lit: &'a lights::Direct,
}

impl Sources<'_, '_> {
    /// The irradiance of each group of `gs` alone: its emissive materials' exitance, its lights'
    /// direct light and (if it holds the sky) the sky's, through the full solve's own steps.
    fn irradiance(&self, gs: &[crate::groups::Group], schedule: &[crate::solve::Step]) -> Vec<Vec<Vec3>> {
        let (scene, texels) = (self.scene, self.texels);
        let bake = self.light.modes.bake();
        let lit: Vec<lights::Direct> = gs
            .iter()
            .map(|g| {
                let lights: Vec<_> = g.lights.iter().map(|&i| scene.lights[i].clone()).collect();
                let bakes: Vec<_> = g.lights.iter().map(|&i| bake[i]).collect();
                lights::direct_by_mode(&lights, &bakes, texels, self.caster.tracer, self.caster.settings.offset)
            })
            .collect();
        let direct: Vec<&[Vec3]> = lit.iter().map(|l| &l.total[..]).collect();
        let exitance: Vec<Box<dyn Fn(usize) -> DVec3 + Sync>> = gs
            .iter()
            .map(|g| {
                Box::new(move |k: usize| {
                    let e = &texels.elements[k];
                    if g.materials[scene.instances[e.instance as usize].material] {
                        (e.emission * std::f32::consts::PI).as_dvec3()
                    } else {
                        DVec3::ZERO
                    }
                }) as Box<dyn Fn(usize) -> DVec3 + Sync>
            })
            .collect();
        let incident: Vec<Box<dyn Fn(usize) -> Vec3 + Sync>> = gs
            .iter()
            .zip(&direct)
            .map(|(g, direct)| {
                Box::new(move |k: usize| {
                    (if g.sky { sky_incident(self.rows, self.light, k) } else { Vec3::ZERO }) + direct[k]
                }) as Box<dyn Fn(usize) -> Vec3 + Sync>
            })
            .collect();
        let sides: Vec<crate::solve::Side> = exitance
            .iter()
            .zip(&incident)
            .map(|(e, i)| crate::solve::Side { exitance: e.as_ref(), incident: i.as_ref() })
            .collect();
        let schedule = if self.gather { schedule } else { &[] };
        let h = crate::solve::replay(texels, &|pb| self.caster.gather_all_many(self.rows, pb), &sides, schedule);
        h.into_iter().zip(&lit).map(|(h, l)| written(h, &l.unwritten)).collect()
    }
}

/// The irradiance the lightmaps hold: `h` less the direct light of lights baked `indirect`
/// (`unwritten`, empty where there is none).
fn written(mut h: Vec<Vec3>, unwritten: &[Vec3]) -> Vec<Vec3> {
    for (h, u) in h.iter_mut().zip(unwritten) {
        *h = (*h - *u).max(Vec3::ZERO);
    }
    h
}

/// `sources` as a function of the rows, which the bake lets go of between two uses.
pub(super) fn with_rows<'a, F: for<'r> Fn(&'r Rows) -> Sources<'a, 'r>>(sources: F) -> F {
    sources
}

/// Each light group's irradiance, through the sweeps together, as many at a time as 256 MiB of
/// their vectors allow (three f64 vectors and an f32 one per texel each), each row decoded once a
/// sweep.
pub(super) fn light_groups(
    sources: &Sources,
    groups: Option<Vec<crate::groups::Group>>,
    solution: &Solution,
    obs: &dyn Observer,
) -> Vec<(crate::groups::Group, Vec<Vec3>)> {
    let Some(groups) = groups else { return Vec::new() };
    obs.stage("light groups", 0);
    let per_group = sources.texels.elements.len().max(1) * 84;
    let batch = ((256usize << 20) / per_group).clamp(1, 16);
    let mut out = Vec::new();
    for chunk in groups.chunks(batch) {
        let h = sources.irradiance(chunk, &solution.schedule);
        out.extend(chunk.iter().cloned().zip(h));
    }
    out
}

/// What the direction gather returns.
pub(super) struct Directions {
    /// Per element, d, where some material gets a direction map.
    pub(super) per_element: Option<Vec<Vec3>>,
    /// Rays it cast.
    pub(super) rays: u64,
    /// With [`Settings::direction_study`], what each encoding loses, per tilt.
    pub(super) study: Vec<crate::direction::Study>,
}

/// The direction maps' gather for the elements of the materials that get one (see
/// [`crate::direction`]).
pub(super) fn directions(
    sources: &Sources,
    solution: &Solution,
    wanted: &[bool],
    settings: &Settings,
    obs: &dyn Observer,
) -> Directions {
    let (scene, texels) = (sources.scene, sources.texels);
    let want: Vec<bool> =
        texels.elements.iter().map(|e| wanted[scene.instances[e.instance as usize].material]).collect();
    if !want.iter().any(|&w| w) {
        return Directions { per_element: None, rays: 0, study: Vec::new() };
    }
    obs.stage("directions", 0);
    let inputs = crate::direction::Inputs {
        caster: sources.caster,
        rows: sources.rows,
        radiosity: &solution.radiosity,
        lights: &sources.light.modes.written(scene),
        sky: Vec3::from(settings.sky),
        sky_map: sources.light.sky_map.is_some(),
        gather: sources.gather,
    };
    let (d, rays) = crate::direction::gather(&inputs, &want);
    let study = if settings.direction_study {
        crate::direction::STUDY_TILTS
            .iter()
            .map(|&tilt| crate::direction::study(&inputs, &want, tilt, crate::direction::STUDY_TEXELS))
            .collect()
    } else {
        Vec::new()
    };
    Directions { per_element: Some(d), rays, study }
}

/// The probes the scene and `--probes` ask for (see [`crate::probes`]), and their report; none
/// when none are asked for.
pub(super) fn probes(
    sources: &Sources,
    solution: &Solution,
    settings: &Settings,
    obs: &dyn Observer,
) -> Option<(crate::probes::ProbeSet, crate::report::ProbesReport)> {
    let scene = sources.scene;
    let nodes = crate::probes::probe_nodes(scene);
    let spacing = crate::probes::spacing(settings.probes, scene.bounds, sources.texels.elements.len());
    if spacing.is_none() && nodes.is_empty() {
        return None;
    }
    obs.stage("probes", 0);
    let t = std::time::Instant::now();
    let lights = sources.light.modes.written(scene);
    let radiosity: Vec<glam::DVec3> = solution.radiosity.iter().map(|b| b.as_dvec3()).collect();
    let patch_radiosity = crate::formfactor::patch_means(sources.texels, &radiosity);
    let inputs = crate::probes::Inputs {
        caster: sources.caster,
        radiosity: &solution.radiosity,
        patch_radiosity: &patch_radiosity,
        lights: &lights,
        sky: Vec3::from(settings.sky),
        units: settings.units,
    };
    let set = crate::probes::bake(&inputs, scene, spacing, &nodes);
    let report = crate::report::ProbesReport {
        count: set.probes.len(),
        spacing: set.grid.as_ref().map(|g| g.spacing),
        rule: set.rule.clone(),
        dropped: set.dropped,
        moved: set.moved,
        from_nodes: nodes.len(),
        nodes_inside: set.nodes_inside.clone(),
        rays: set.rays,
        seconds: t.elapsed().as_secs_f64(),
    };
    Some((set, report))
}

/// The images a bake writes, per atlas.
pub(super) struct Maps {
    /// Per element, whether it samples inside geometry ([`inside`]): filled from its neighbours.
    pub(super) invalid: Vec<bool>,
    /// One lightmap per atlas.
    pub(super) lightmaps: Vec<Lightmap>,
    /// Their files.
    pub(super) lightmap_files: Vec<String>,
    /// Each light group's.
    pub(super) groups: Vec<GroupLightmaps>,
    /// Per atlas, its direction map where it has one.
    pub(super) directions: Vec<Option<Lightmap>>,
    /// Their files.
    pub(super) direction_files: Vec<Option<String>>,
    /// Per atlas, its shadow mask (`--shadowmask` with lights baked `indirect`).
    pub(super) shadowmasks: Vec<Option<image::RgbaImage>>,
    /// Their files.
    pub(super) shadowmask_files: Vec<Option<String>>,
}

/// The lightmaps, the light groups' and the direction maps.
pub(super) fn maps(
    sources: &Sources,
    solution: &Solution,
    group_irradiance: Vec<(crate::groups::Group, Vec<Vec3>)>,
    directions: &Directions,
    wanted: &[bool],
    settings: &Settings,
) -> Maps {
    let (scene, unwrap, texels, rows) = (sources.scene, sources.caster.unwrap, sources.texels, sources.rows);
    let invalid = filled_texels(texels, rows);
    let unwritten = &sources.lit.unwritten;
    let own = (!unwritten.is_empty()).then(|| written(solution.irradiance.clone(), unwritten));
    let irradiance = own.as_deref().unwrap_or(&solution.irradiance);
    let (lightmaps, lightmap_files) = self::lightmaps(scene, unwrap, texels, irradiance, &invalid, settings);
    let groups = group_irradiance
        .into_iter()
        .map(|(group, irradiance)| {
            let (maps, _) = self::lightmaps(scene, unwrap, texels, &irradiance, &invalid, settings);
            let files = lightmap_files.iter().map(|f| crate::groups::file_of(f, &group.name)).collect();
            GroupLightmaps { group, lightmaps: maps, files }
        })
        .collect();
    let d = directions.per_element.as_deref();
    let (directions, direction_files) = direction_maps(unwrap, texels, d, wanted, &invalid, &lightmap_files, settings);
    let (shadowmasks, shadowmask_files) = shadowmasks(sources, &invalid, &lightmap_files, settings);
    Maps { invalid, lightmaps, lightmap_files, groups, directions, direction_files, shadowmasks, shadowmask_files }
}

/// What the stages before the form-factor pass made, which the bake in memory keeps.
pub(super) struct Front {
    pub(super) scene: Scene,
    pub(super) unwrap: Unwrap,
    pub(super) texels: Texels,
    pub(super) tracer: Tracer,
    pub(super) light: Lighting,
    pub(super) ff: FormFactorSettings,
}

/// The bake in memory, from what the stages returned.
pub(super) fn baked(
    front: Front,
    rows: Rows,
    solution: Solution,
    maps: Maps,
    directions: Directions,
    report: Report,
    probes: Option<crate::probes::ProbeSet>,
) -> Baked {
    Baked {
        scene: front.scene,
        unwrap: front.unwrap,
        texels: front.texels,
        rows,
        solution,
        lightmaps: maps.lightmaps,
        lightmap_files: maps.lightmap_files,
        report,
        tracer: front.tracer,
        sky_map: front.light.sky_map,
        offset: front.ff.offset,
        groups: maps.groups,
        directions: maps.directions,
        direction_files: maps.direction_files,
        shadowmasks: maps.shadowmasks,
        shadowmask_files: maps.shadowmask_files,
        direction: directions.per_element.unwrap_or_default(),
        direction_study: directions.study,
        probes,
    }
}

/// Per texel, whether the lightmap fills it from its neighbours instead of writing its own light:
/// it samples inside geometry (most of its hemicube meets back faces and hardly any of it leaves
/// the scene) or a facing surface touches it.
pub fn filled_texels(texels: &Texels, rows: &Rows) -> Vec<bool> {
    (rows.absorbed_unmapped.iter().zip(&rows.escaped))
        .zip(&texels.elements)
        .map(|((&f, &e), el)| el.touching || inside(f, e))
        .collect()
}

/// Whether a texel whose hemicube lost `lost` to back faces and saw `escaped` of it leave the scene
/// samples inside geometry: most of it meets back faces and hardly any leaves. A texel that sees
/// the sky past backs (the ground outside a level's shell, whose walls face in) is outside
/// everything and keeps its own gather.
pub fn inside(lost: f32, escaped: f32) -> bool {
    lost > 0.5 && escaped < 0.01
}

/// One lightmap per atlas in the settings' units, and its file name in the output folder.
pub(super) fn lightmaps(
    scene: &Scene,
    unwrap: &Unwrap,
    texels: &Texels,
    irradiance: &[Vec3],
    invalid: &[bool],
    settings: &Settings,
) -> (Vec<Lightmap>, Vec<String>) {
    let scale = (1.0 / settings.units.intensity()) as f32;
    let maps = unwrap
        .atlases
        .iter()
        .enumerate()
        .map(|(ai, a)| {
            let mut lm = lightmap::build(ai, a, texels, irradiance, invalid, settings.dilate);
            if scale != 1.0 {
                lm.texels.iter_mut().flatten().for_each(|x| *x *= scale);
            }
            lm
        })
        .collect();
    let shared = settings.unwrap.atlas == unwrap::AtlasMode::Shared;
    let files = unwrap
        .atlases
        .iter()
        .enumerate()
        .map(|(ai, a)| match (shared, &a.materials[..]) {
            (false, [one]) => format!("lightmaps/{}.exr", scene.materials[*one].name),
            _ => format!("lightmaps/page_{ai}.exr"),
        })
        .collect();
    (maps, files)
}

/// Per atlas holding a material that gets one, the direction map ((d + 1) / 2 per texel, dilated
/// as the lightmap is) and its file name beside the lightmap's (`<x>.exr` → `<x>.dir.exr`).
pub(super) fn direction_maps(
    unwrap: &Unwrap,
    texels: &Texels,
    directions: Option<&[Vec3]>,
    want_materials: &[bool],
    invalid: &[bool],
    lightmap_files: &[String],
    settings: &Settings,
) -> (Vec<Option<Lightmap>>, Vec<Option<String>>) {
    let Some(d) = directions else {
        return (vec![None; unwrap.atlases.len()], vec![None; unwrap.atlases.len()]);
    };
    let encoded: Vec<Vec3> = d.iter().map(|v| (*v + Vec3::ONE) * 0.5).collect();
    let mut maps = Vec::new();
    let mut files = Vec::new();
    for (ai, a) in unwrap.atlases.iter().enumerate() {
        if !a.materials.iter().any(|&m| want_materials[m]) {
            maps.push(None);
            files.push(None);
            continue;
        }
        let f = &lightmap_files[ai];
        maps.push(Some(lightmap::build(ai, a, texels, &encoded, invalid, settings.dilate)));
        files.push(Some(format!("{}.dir.exr", f.strip_suffix(".exr").unwrap_or(f))));
    }
    (maps, files)
}

/// Per atlas, the shadow mask of the lights that take a channel (see [`lights::shadowmask`]),
/// dilated as the lightmap is, as an RGBA8 image (channels no light takes hold 1), and its file
/// beside the lightmap's (`<x>.exr` → `<x>.shadowmask.png`); none without such lights.
fn shadowmasks(
    sources: &Sources,
    invalid: &[bool],
    lightmap_files: &[String],
    settings: &Settings,
) -> (Vec<Option<image::RgbaImage>>, Vec<Option<String>>) {
    let (unwrap, texels, caster) = (sources.caster.unwrap, sources.texels, sources.caster);
    let lights = sources.light.modes.shadowmask_lights(sources.scene);
    if lights.is_empty() {
        return (vec![None; unwrap.atlases.len()], vec![None; unwrap.atlases.len()]);
    }
    let v = lights::shadowmask(&lights, texels, caster.tracer, caster.settings.offset);
    let rgb: Vec<Vec3> = v.iter().map(|m| Vec3::new(m[0], m[1], m[2])).collect();
    let alpha: Vec<Vec3> = v.iter().map(|m| Vec3::splat(m[3])).collect();
    let byte = |x: f32| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    let mut images = Vec::new();
    let mut files = Vec::new();
    for (ai, a) in unwrap.atlases.iter().enumerate() {
        let (c, al) = (
            lightmap::build(ai, a, texels, &rgb, invalid, settings.dilate),
            lightmap::build(ai, a, texels, &alpha, invalid, settings.dilate),
        );
        let mut img = image::RgbaImage::new(c.width, c.height);
        for (k, p) in img.pixels_mut().enumerate() {
            let (t, covered) = (c.texels[k], c.covered[k] || al.covered[k]);
            *p = if covered || t != [0.0; 3] {
                image::Rgba([byte(t[0]), byte(t[1]), byte(t[2]), byte(al.texels[k][0])])
            } else {
                // No surface reads it: unshadowed.
                image::Rgba([255; 4])
            };
        }
        let f = &lightmap_files[ai];
        images.push(Some(img));
        files.push(Some(format!("{}.shadowmask.png", f.strip_suffix(".exr").unwrap_or(f))));
    }
    (images, files)
}
