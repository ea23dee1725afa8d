//! `report.json` assembled from what the stages returned: the materials and pages, the audit,
//! the plan's closing lines, the warnings and everything the bake decided and measured.

use super::audit::{Audit, AuditInputs};
use super::maps::{Directions, Maps, Sources};
use super::{Clock, Run};
use crate::formfactor::Rows;
use crate::raster::Texels;
use crate::report::{CacheReport, Counters, EmittersReport, MaterialReport, Report, RowsReport, SolverReport};
use crate::settings::Settings;
use crate::solve::Solution;

/// What the report is made of: the stages' output and what the bake decided.
pub(super) struct Inputs<'a> {
    pub(super) run: &'a Run<'a>,
    pub(super) sources: &'a Sources<'a, 'a>,
    pub(super) solution: &'a Solution,
    pub(super) maps: &'a Maps,
    pub(super) directions: &'a Directions,
    /// Per scene material, whether it got a direction map.
    pub(super) wanted: &'a [bool],
    /// Bytes the rows were allowed under `--max-memory`.
    pub(super) budget: Option<usize>,
}

/// What the stages measured besides their output.
pub(super) struct Measured {
    /// The cache's report and the warning of a cache that was not written.
    pub(super) cache: (CacheReport, Option<String>),
    /// What the emitter sampling decided.
    pub(super) emitters: EmittersReport,
    /// Shadow rays toward punctual lights.
    pub(super) shadow_rays: u64,
    /// Each stage's time and peak.
    pub(super) clock: Clock,
}

/// The report of a bake.
pub(super) fn report(r: &Inputs, m: Measured) -> Report {
    let Measured { cache: (cache, cache_warning), emitters, shadow_rays, clock } = m;
    let mut warnings = r.sources.scene.warnings.clone();
    warnings.extend(cache_warning);
    warnings.extend(solve_warning(r.solution));
    let MaterialReports { mut materials, report_of, mut pages } = material_reports(r);
    let inputs = AuditInputs {
        scene: r.sources.scene,
        texels: r.sources.texels,
        rows: r.sources.rows,
        solution: r.solution,
        lightmaps: &r.maps.lightmaps,
        light: r.sources.light,
        direct: &r.sources.lit.total,
        report_of: &report_of,
        caster: r.sources.gather.then_some(r.sources.caster),
    };
    let audit = Audit::of(&inputs, &mut materials);
    let notes = texel_notes(r.sources.texels, &r.maps.invalid, audit.hidden);
    let mut plan = r.sources.light.plan.clone();
    plan.note_openness(audit.escaped_fraction, r.sources.gather, r.sources.light.has_sky);
    for ((page, file), mask) in pages.iter_mut().zip(&r.maps.direction_files).zip(&r.maps.shadowmask_files) {
        page.direction = file.clone();
        page.shadowmask = mask.clone();
    }
    let light_groups = r
        .maps
        .groups
        .iter()
        .map(|g| crate::report::LightGroupReport {
            name: g.group.name.clone(),
            sources: g.group.sources.clone(),
            files: g.files.clone(),
        })
        .collect();
    let rows = RowsReport::new(
        r.sources.rows,
        r.sources.texels.elements.len(),
        r.run.settings,
        r.sources.caster.unwrap.level,
        r.budget,
    );
    let parts = Parts { rows, cache, emitters, shadow_rays, clock, audit, plan, materials, pages, warnings };
    Report { light_groups, notes, ..assemble(r, parts) }
}

/// What the report holds besides the stages' output.
pub(super) struct Parts {
    rows: RowsReport,
    cache: CacheReport,
    emitters: EmittersReport,
    shadow_rays: u64,
    clock: Clock,
    audit: Audit,
    plan: crate::plan::Plan,
    materials: Vec<MaterialReport>,
    pages: Vec<crate::report::PageReport>,
    warnings: Vec<String>,
}

pub(super) fn assemble(r: &Inputs, p: Parts) -> Report {
    let (rows, solution) = (r.sources.rows, r.solution);
    Report {
        version: env!("CARGO_PKG_VERSION").into(),
        input: r.run.input.display().to_string(),
        settings: serde_json::to_value(r.run.settings).unwrap_or_default(),
        triangles: r.sources.scene.instances.iter().map(|i| i.file_triangle_count()).sum(),
        instances: r.sources.scene.instances.len(),
        texels_per_unit: r.sources.caster.unwrap.texels_per_unit,
        level: r.sources.caster.unwrap.level,
        hemicube_resolution: r.run.settings.hemicube_for(r.sources.caster.unwrap.level),
        refine_hemicube_resolution: if r.run.settings.interpolation_for(r.sources.caster.unwrap.level).spread > 0.0 {
            r.run.settings.refine_hemicube_for(r.sources.caster.unwrap.level)
        } else {
            r.run.settings.hemicube_for(r.sources.caster.unwrap.level)
        },
        interpolation: r.run.settings.interpolation_for(r.sources.caster.unwrap.level),
        elements: r.sources.texels.elements.len(),
        patches: r.sources.texels.patch_area.len(),
        form_factors: rows.entries,
        rows: p.rows,
        cache: p.cache,
        emitters: p.emitters,
        rays: rows.rays,
        escaped_fraction: p.audit.escaped_fraction,
        timings: p.clock.timings,
        stage_peak_mib: p.clock.peaks,
        solver: SolverReport {
            sweeps: solution.sweeps,
            last_change: solution.last_change,
            residual: solution.residual,
            converged: solution.converged,
        },
        energy: p.audit.energy,
        units: r.run.settings.units,
        plan: p.plan,
        counters: Counters {
            hemicube_rays: rows.rays,
            shadow_rays: p.shadow_rays,
            direction_rays: r.directions.rays,
            emitter_rays: rows.emitter_rays,
            textures_decoded: r.sources.scene.images.len(),
            solver_sweeps: solution.sweeps,
            bounce_sweeps: solution.sweeps.saturating_sub(1),
            alpha_tests: r.sources.caster.tracer.alpha_tests(),
        },
        materials: p.materials,
        pages: p.pages,
        light_groups: Vec::new(),
        warnings: p.warnings,
        notes: Vec::new(),
        lights: r.sources.light.modes.all.clone(),
        peak_memory_mib: crate::memory::peak_memory_mib(),
        pictures: None,
        web: None,
        probes: None,
    }
}

/// The warning of a solve that did not converge: its values are not final, which the user must
/// act on (a looser tolerance, more sweeps, or reflectance below 1).
pub(super) fn solve_warning(solution: &Solution) -> Option<String> {
    (!solution.converged).then(|| {
        format!(
            "the solve did not converge in {} sweeps ({}; estimated remaining error {:.3e}); values are finite but not final",
            solution.sweeps,
            solution.note.as_deref().unwrap_or("unknown reason"),
            solution.residual
        )
    })
}

/// What the bake did about texels that are expected in any scene with objects standing on or
/// touching others (`invalid`: the texels that sample inside geometry): information, not a fault.
pub(super) fn texel_notes(texels: &Texels, invalid: &[bool], hidden: usize) -> Vec<String> {
    let mut notes = Vec::new();
    if texels.relocated > 0 {
        notes.push(format!(
            "{} texel(s) lie partly inside geometry (under a standing or touching object): each samples and counts only its visible part",
            texels.relocated
        ));
    }
    let n_invalid = invalid.iter().filter(|&&x| x).count();
    if n_invalid > 0 {
        notes.push(format!("{n_invalid} texel(s) sample inside geometry; they are filled from their valid neighbours"));
    }
    if texels.touching > 0 {
        notes.push(format!(
            "{} texel(s) face another surface nearer than 1/{:.0} of their side (a gap the lightmap cannot resolve): taken as touching it, they count as covered",
            texels.touching,
            1.0 / crate::raster::CONTACT_SHARE
        ));
    }
    if hidden > 0 {
        notes.push(format!(
            "{hidden} texel(s) lie under another surface (coplanar duplicates or touching faces); they are left out of the energy audit"
        ));
    }
    notes
}

/// One report per baked material, with its texel sums still zero (the audit adds them), and one
/// per lightmap page.
pub(super) fn material_reports(r: &Inputs) -> MaterialReports {
    let (scene, unwrap, lightmap_files) = (r.sources.scene, r.sources.caster.unwrap, &r.maps.lightmap_files);
    let sets = crate::export::lightmap_sets(scene, unwrap);
    let mut materials: Vec<(usize, MaterialReport)> = Vec::new();
    let mut pages = Vec::new();
    for (ai, a) in unwrap.atlases.iter().enumerate() {
        for (k, &mi) in a.materials.iter().enumerate() {
            let m = &scene.materials[mi];
            materials.push((
                mi,
                MaterialReport {
                    name: m.name.clone(),
                    gltf_index: m.gltf_index,
                    lightmap: lightmap_files[ai].clone(),
                    direction: None,
                    shadowmask: None,
                    width: a.width,
                    height: a.height,
                    tex_coord: sets[mi],
                    kept_existing_uvs: a.kept_existing_uvs,
                    unwrap_note: a.note.clone(),
                    atlas: a.material_stats.get(k).cloned(),
                    texels: 0,
                    area: 0.0,
                    texel_sum: [0.0; 3],
                    energy: [0.0; 3],
                },
            ));
        }
        pages.push(crate::report::PageReport {
            lightmap: lightmap_files[ai].clone(),
            direction: None,
            shadowmask: None,
            width: a.width,
            height: a.height,
            materials: a.materials.iter().map(|&mi| scene.materials[mi].name.clone()).collect(),
            kept_existing_uvs: a.kept_existing_uvs,
            atlas: a.stats.clone(),
        });
    }
    materials.sort_by_key(|(mi, _)| *mi);
    let mut report_of = vec![usize::MAX; scene.materials.len()];
    for (k, (mi, _)) in materials.iter().enumerate() {
        report_of[*mi] = k;
    }
    let mut materials: Vec<MaterialReport> = materials.into_iter().map(|(_, m)| m).collect();
    for (ai, a) in unwrap.atlases.iter().enumerate() {
        for &mi in &a.materials {
            if let (Some(file), Some(m)) = (&r.maps.direction_files[ai], materials.get_mut(report_of[mi])) {
                m.direction = r.wanted[mi].then(|| file.clone());
            }
            if let Some(m) = materials.get_mut(report_of[mi]) {
                m.shadowmask = r.maps.shadowmask_files[ai].clone();
            }
        }
    }
    MaterialReports { materials, report_of, pages }
}

/// The material and page reports.
pub(super) struct MaterialReports {
    /// One per baked material, in material order.
    materials: Vec<MaterialReport>,
    /// Scene material → its entry in `materials`.
    report_of: Vec<usize>,
    /// One per lightmap page.
    pages: Vec<crate::report::PageReport>,
}

impl RowsReport {
    fn new(rows: &Rows, elements: usize, settings: &Settings, level: bool, budget: Option<usize>) -> RowsReport {
        let mib = rows.bytes as f64 / 1048576.0;
        let cast = elements - rows.interpolated;
        let kept = cast - rows.recast;
        let mut decision = match settings.max_memory {
            _ if rows.rays == 0 => "no hemicube was cast".to_string(),
            Some(m) if rows.recast > 0 => format!(
                "{kept} of {cast} rows kept ({mib:.1} MiB, {:.1} MiB allowed under --max-memory {m}); {} cast again at every sweep",
                budget.unwrap_or(0) as f64 / 1048576.0,
                rows.recast
            ),
            _ => format!(
                "all {cast} rows kept: {mib:.1} MiB, {:.1} bytes per texel, {:.2} bytes per form factor",
                rows.bytes as f64 / elements.max(1) as f64,
                rows.bytes as f64 / rows.entries.max(1) as f64
            ),
        };
        if rows.rays > 0 && settings.max_memory.is_none() {
            let mib = |b: usize| b as f64 / 1048576.0;
            decision += &if rows.decoded > 0 {
                format!("; decoded for the sweeps ({:.1} MiB more)", mib(rows.decoded))
            } else {
                format!(
                    "; read encoded at every sweep (decoded they would take {:.1} MiB, over the {:.0} MiB a bake decodes)",
                    mib(rows.decoded_size()),
                    mib(settings.decoded_rows_max)
                )
            };
        }
        if rows.emitter_recast > 0 {
            decision +=
                &format!("; {} texels' rows to the sampled emitters sampled again at every sweep", rows.emitter_recast);
        }
        let i = settings.interpolation_for(level);
        if i.spread > 0.0 && rows.rays > 0 {
            decision += &format!(
                "; {} of {elements} texels ({:.0} %) interpolated from their neighbours' hemicubes (--interpolate {} --interpolate-stride {})",
                rows.interpolated,
                100.0 * rows.interpolated as f64 / elements.max(1) as f64,
                i.spread,
                i.stride
            );
        }
        RowsReport {
            kept,
            recast: rows.recast,
            interpolated: rows.interpolated,
            mib,
            decoded_mib: (rows.decoded > 0).then(|| rows.decoded as f64 / 1048576.0),
            budget_mib: budget.map(|b| b as f64 / 1048576.0),
            decision,
        }
    }
}
