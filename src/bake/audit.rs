//! The energy audit: power in (emission, sky, punctual lights) against power out (absorbed,
//! escaped, absorbed on back faces, passed on through panes) over the visible texels.

use super::stages::{sky_incident, Lighting};
use crate::formfactor::Rows;
use crate::lightmap::Lightmap;
use crate::raster::Texels;
use crate::report::{Energy, MaterialReport};
use crate::scene::Scene;
use crate::solve::Solution;
use glam::{DVec3, Vec3};

/// What the energy audit reads.
pub(super) struct AuditInputs<'a> {
    pub(super) scene: &'a Scene,
    pub(super) texels: &'a Texels,
    pub(super) rows: &'a Rows,
    pub(super) solution: &'a Solution,
    pub(super) lightmaps: &'a [Lightmap],
    pub(super) light: &'a Lighting,
    pub(super) direct: &'a [Vec3],
    /// Scene material → its entry in the material reports.
    pub(super) report_of: &'a [usize],
}

/// The energy audit: power in (emission, sky, punctual lights) against power out (absorbed,
/// escaped, absorbed on back faces) over the visible texels.
pub(super) struct Audit {
    pub(super) energy: Energy,
    /// Texels under another surface, left out.
    pub(super) hidden: usize,
    /// Area-weighted share of hemicube rays that escape the scene.
    pub(super) escaped_fraction: f64,
}

impl Audit {
    /// The audit, adding each material's texel count, area, texel sum and energy to `materials`
    /// (one per baked material, in material order).
    pub(super) fn of(a: &AuditInputs, materials: &mut [MaterialReport]) -> Audit {
        let mut energy = Energy::default();
        let mut hidden = 0usize;
        let (mut esc_w, mut area_total) = (0.0f64, 0.0f64);
        let add = |acc: &mut [f64; 3], v: DVec3| {
            acc[0] += v.x;
            acc[1] += v.y;
            acc[2] += v.z;
        };
        let rows = a.rows;
        for (i, e) in a.texels.elements.iter().enumerate() {
            let area = e.area as f64;
            let h = a.solution.irradiance[i].as_dvec3();
            let b = a.solution.radiosity[i].as_dvec3();
            let m = &mut materials[a.report_of[a.scene.instances[e.instance as usize].material]];
            m.texels += 1;
            // What an image viewer sums: the texel as written (an invalid texel holds its
            // neighbours' fill there, not its own gather).
            let lm = &a.lightmaps[e.atlas as usize];
            add(&mut m.texel_sum, DVec3::from(lm.texels[(e.y * lm.width + e.x) as usize].map(f64::from)));
            if e.hidden {
                // Covered by another surface: what arrives there lands on the cover.
                hidden += 1;
                continue;
            }
            m.area += area;
            add(&mut m.energy, h * area);
            add(&mut energy.emitted, (e.emission * std::f32::consts::PI).as_dvec3() * area);
            let tau = a.texels.transmittance.get(i).copied().unwrap_or(Vec3::ZERO).as_dvec3();
            let sky = sky_incident(rows, a.light, i).as_dvec3();
            add(&mut energy.sky, sky * area);
            add(&mut energy.lights, a.direct[i].as_dvec3() * area);
            add(&mut energy.absorbed, ((Vec3::ONE - e.albedo).as_dvec3() - tau) * h * area);
            add(&mut energy.escaped, b * area * (rows.escaped[i] as f64 + rows.escaped_through(i).as_dvec3()));
            add(
                &mut energy.absorbed_back_faces,
                b * area * (rows.absorbed_unmapped[i] as f64 + rows.lost_through(i).as_dvec3()),
            );
            add(&mut energy.passed_on, tau * (sky + a.direct[i].as_dvec3()) * area);
            esc_w += rows.escaped[i] as f64 * area;
            area_total += area;
        }
        let sum3 = |x: [f64; 3]| x[0] + x[1] + x[2];
        let out =
            sum3(energy.absorbed) + sum3(energy.escaped) + sum3(energy.absorbed_back_faces) + sum3(energy.passed_on);
        let power_in = sum3(energy.emitted) + sum3(energy.sky) + sum3(energy.lights);
        energy.balance_error = (power_in - out).abs() / power_in.max(f64::MIN_POSITIVE);
        Audit { energy, hidden, escaped_fraction: esc_w / area_total.max(f64::MIN_POSITIVE) }
    }
}
