//! The plan: what the scene calls for, decided from the loaded scene before any heavy work. Each
//! effect is on or off with its reason in one line; the bake runs only what is on.

use crate::scene::{Alpha, LightKind, Scene};
use crate::settings::Settings;
use serde::Serialize;

/// One effect and the decision about it.
#[derive(Clone, Debug, Serialize)]
pub struct Effect {
    /// Short name.
    pub name: &'static str,
    /// Whether the bake simulates it.
    pub on: bool,
    /// Why, in one line.
    pub reason: String,
}

/// What the scene calls for.
#[derive(Clone, Debug, Serialize)]
pub struct Plan {
    /// Materials with an emissive factor that some triangle uses.
    pub emissive_materials: usize,
    /// Their surface area (world units²).
    pub emissive_area: f64,
    /// Σ π·L·A over emitting triangles, per channel (before emissive textures).
    pub emitted_power: [f64; 3],
    /// KHR_lights_punctual lights by type: point, spot, directional.
    pub lights: [usize; 3],
    /// Images that must be decoded, with what reads them.
    pub textures: Vec<String>,
    /// Materials with alphaMode MASK.
    pub mask_materials: usize,
    /// Materials with alphaMode BLEND.
    pub blend_materials: usize,
    /// Double-sided materials.
    pub double_sided_materials: usize,
    /// Materials with a KHR_materials_transmission factor above 0 and a base colour that is not
    /// black: light passes through them.
    pub transmitting_materials: usize,
    /// Area-weighted mean reflectance (largest channel; base colour factor × the texture's mean).
    pub mean_reflectance: f64,
    /// Bounces that can still carry more than the tolerance: ⌈ln(tolerance) / ln(ρ̄)⌉ (an upper
    /// bound; light escaping an open scene makes it fewer).
    pub bounces: u32,
    /// Whether the hemicube gather runs (emissive surfaces, sky, or bounces of lights).
    pub gather: bool,
    /// Whether anything emits light.
    pub emits: bool,
    /// The effects, each on or off with its reason.
    pub effects: Vec<Effect>,
    /// How closed the scene is, once the hemicubes have measured it: the share of what texels
    /// see that leaves the scene, and what that means for a sky.
    pub openness: Option<String>,
}

fn plural(n: usize, one: &str) -> String {
    if n == 1 {
        format!("1 {one}")
    } else {
        format!("{n} {one}s")
    }
}

/// Looks at the scene and the settings and decides what to simulate.
pub fn analyse(scene: &Scene, settings: &Settings) -> Plan {
    let n_mat = scene.materials.len();
    let (used, area) = material_areas(scene);
    let mats = || (0..n_mat).filter(|&m| used[m]);
    let emissive: Vec<usize> = mats().filter(|&m| scene.materials[m].emission.max_element() > 0.0).collect();
    let emissive_area: f64 = emissive.iter().map(|&m| area[m]).sum();
    let mut emitted_power = [0.0f64; 3];
    for &m in &emissive {
        let e = scene.materials[m].emission;
        for (k, p) in emitted_power.iter_mut().enumerate() {
            *p += std::f64::consts::PI * e[k] as f64 * area[m];
        }
    }
    let mut lights = [0usize; 3];
    let shining: Vec<_> = scene.lights.iter().filter(|l| l.intensity.max_element() > 0.0).collect();
    for l in &shining {
        lights[match l.kind {
            LightKind::Point => 0,
            LightKind::Spot { .. } => 1,
            LightKind::Directional => 2,
        }] += 1;
    }
    let mut textures = Vec::new();
    for m in mats() {
        let mat = &scene.materials[m];
        if let Some(t) = &mat.albedo_texture {
            textures.push(format!("base colour of {} (image {})", mat.name, t.image));
        }
        if let Some(t) = &mat.emission_texture {
            textures.push(format!("emission of {} (image {})", mat.name, t.image));
        }
        if let Some((_, _, t)) = &mat.metallic {
            textures.push(format!("metallic of {} (image {})", mat.name, t.image));
        }
        if let Some(t) = mat.transmission_texture.as_ref().filter(|_| mat.transmits()) {
            textures.push(format!("transmission of {} (image {})", mat.name, t.image));
        }
        if let Some((t, _)) = &mat.normal_texture {
            textures
                .push(format!("normal map of {} (image {}, for the preview's directional shading)", mat.name, t.image));
        }
    }
    let mask_materials = mats().filter(|&m| matches!(scene.materials[m].alpha, Alpha::Mask(_))).count();
    let blend_materials = mats().filter(|&m| scene.materials[m].alpha == Alpha::Blend).count();
    let double_sided_materials = mats().filter(|&m| scene.materials[m].double_sided).count();
    let transmitting_materials = mats().filter(|&m| scene.materials[m].transmits()).count();
    let mean_reflectance = mean_reflectance(scene, &used, &area);
    let reflects = mats().any(|m| scene.materials[m].albedo.max_element() > 0.0);
    let tol = settings.solve.tolerance.clamp(1e-12, 0.5);
    let bounces = if !reflects {
        0
    } else if mean_reflectance >= 1.0 {
        u32::MAX
    } else {
        (tol.ln() / mean_reflectance.max(1e-12).ln()).ceil().max(1.0) as u32
    };
    let has_sky = settings.has_sky();
    let gather = !emissive.is_empty() || has_sky || (reflects && !shining.is_empty());
    let emits = !emissive.is_empty() || !shining.is_empty() || has_sky;

    let mut plan = Plan {
        emissive_materials: emissive.len(),
        emissive_area,
        emitted_power,
        lights,
        textures,
        mask_materials,
        blend_materials,
        double_sided_materials,
        transmitting_materials,
        mean_reflectance,
        bounces,
        gather,
        emits,
        effects: Vec::new(),
        openness: None,
    };
    plan.effects = source_effects(&plan, scene, settings);
    plan.effects.extend(cost_effects(&plan));
    plan.effects.extend(gather_effects(&plan, settings, reflects));
    plan.effects.push(contact_effect(scene, settings));
    plan
}

/// Whether the contact cuts ([`crate::cut`]) changed the scene's triangles, and how.
fn contact_effect(scene: &Scene, settings: &Settings) -> Effect {
    let c = crate::cut::summary(scene);
    let reason = if settings.unwrap.contact_cuts == crate::settings::ContactCuts::Off {
        "--contact-cuts off: a floor's lightmap may run under the walls that stand on it".into()
    } else if c.cut == 0 {
        "no surface stands on or passes through a triangle that gets new lightmap UVs".into()
    } else {
        format!(
            "{} cut where other surfaces stand on them ({} split to match, {} in all, {}): their lightmaps stop at the foot of each wall",
            plural(c.cut, "triangle"),
            c.conformed,
            plural(c.pieces, "piece"),
            plural(c.instances, "primitive")
        )
    };
    Effect { name: "contact cuts", on: c.cut > 0, reason }
}

/// Which materials some triangle uses, and each material's area (world units²).
fn material_areas(scene: &Scene) -> (Vec<bool>, Vec<f64>) {
    let n_mat = scene.materials.len();
    let mut used = vec![false; n_mat];
    let mut area = vec![0.0f64; n_mat];
    for inst in &scene.instances {
        used[inst.material] = true;
        for t in 0..inst.triangle_count() {
            let [a, b, c] = inst.triangle(t);
            area[inst.material] += 0.5 * (b - a).cross(c - a).length() as f64;
        }
    }
    (used, area)
}

/// The area-weighted mean reflectance of the used materials, in the channel where it is largest.
fn mean_reflectance(scene: &Scene, used: &[bool], area: &[f64]) -> f64 {
    let n_mat = scene.materials.len();
    let mats = || (0..n_mat).filter(|&m| used[m]);
    let total_area: f64 = area.iter().sum();
    // A base colour texture scales the factor by its mean (texel-weighted, not area-weighted).
    let reflectance = |m: usize| -> [f64; 3] {
        let mat = &scene.materials[m];
        let mut r = mat.albedo.to_array().map(f64::from);
        if let Some((colour, factor, t)) = &mat.metallic {
            // The texture's mean metallic share in place of the bound.
            let img = &scene.images[t.image];
            let n = img.pixels.len().max(1) as f64;
            let diffuse = img.pixels.iter().map(|p| 1.0 - (factor * p[2]).clamp(0.0, 1.0) as f64).sum::<f64>() / n;
            r = colour.to_array().map(|c| c as f64 * diffuse);
        }
        if let Some(t) = &mat.albedo_texture {
            let img = &scene.images[t.image];
            let n = img.pixels.len().max(1) as f64;
            for (k, r) in r.iter_mut().enumerate() {
                *r *= img.pixels.iter().map(|p| p[k] as f64).sum::<f64>() / n;
            }
        }
        r
    };
    if total_area > 0.0 {
        let per: Vec<[f64; 3]> = (0..n_mat).map(|m| if used[m] { reflectance(m) } else { [0.0; 3] }).collect();
        (0..3).map(|k| mats().map(|m| per[m][k] * area[m]).sum::<f64>() / total_area).fold(0.0, f64::max)
    } else {
        0.0
    }
}

/// What emits light, and the textures the bake decodes.
fn source_effects(plan: &Plan, scene: &Scene, settings: &Settings) -> Vec<Effect> {
    let emissive = plan.emissive_materials;
    let shining = plan.lights.iter().sum::<usize>();
    let sky = settings.sky;
    let has_sky = settings.has_sky();
    let textures = &plan.textures;
    let (emissive_area, emitted_power, lights) = (plan.emissive_area, plan.emitted_power, plan.lights);
    let mut effects = Vec::new();
    let mut effect = |name, on, reason: String| effects.push(Effect { name, on, reason });
    effect(
        "emissive surfaces",
        emissive != 0,
        if emissive == 0 {
            "no material that a triangle uses has an emissive factor".into()
        } else {
            format!(
                "{}, area {:.4}, emitting {:.4e} lm (π·L·A, before textures)",
                plural(emissive, "material"),
                emissive_area,
                emitted_power.iter().sum::<f64>() / 3.0
            )
        },
    );
    effect(
        "punctual lights",
        shining != 0,
        if shining == 0 {
            match scene.lights.len() {
                0 => "the scene places no KHR_lights_punctual light".into(),
                n => format!("{} placed, all of zero intensity", plural(n, "light")),
            }
        } else {
            format!(
                "{} point, {} spot, {} directional: one shadow ray per texel and light",
                lights[0], lights[1], lights[2]
            )
        },
    );
    effect(
        "sky",
        has_sky,
        if let Some(map) = &settings.sky_map {
            format!("--sky-exr {}: rays that leave the scene gather it by direction", map.display())
        } else if has_sky {
            format!("--sky {},{},{}: rays that leave the scene gather it", sky[0], sky[1], sky[2])
        } else {
            "no --sky (glTF has none)".into()
        },
    );
    effect(
        "compressed input",
        scene.decoded.any(),
        if scene.decoded.any() {
            format!("decoded {}", scene.decoded.describe())
        } else {
            "plain buffers and PNG/JPEG images: nothing to decode".into()
        },
    );
    effect(
        "textures",
        !textures.is_empty(),
        if textures.is_empty() {
            "no material reads a base colour or emissive texture (with a non-zero factor)".into()
        } else {
            format!("decoding {}: {}", plural(scene.images.len(), "image"), textures.join(", "))
        },
    );
    effects
}

/// What the rays must do at the surfaces they meet: alpha tests, panes, sides.
fn cost_effects(plan: &Plan) -> Vec<Effect> {
    let (mask_materials, blend_materials, double_sided_materials, transmitting) =
        (plan.mask_materials, plan.blend_materials, plan.double_sided_materials, plan.transmitting_materials);
    let mut effects = Vec::new();
    let mut effect = |name, on, reason: String| effects.push(Effect { name, on, reason });
    effect(
        "alpha mask",
        mask_materials > 0,
        if mask_materials == 0 {
            "no MASK material: no alpha test".into()
        } else {
            format!(
                "{}: rays pass where base colour alpha is below the cutoff (an alpha test per hit on them)",
                plural(mask_materials, "MASK material")
            )
        },
    );
    effect(
        "transmission",
        transmitting > 0,
        if transmitting == 0 {
            "no material lets light through (KHR_materials_transmission): every ray stops at the first surface".into()
        } else {
            format!(
                "{} with KHR_materials_transmission: light passes straight through them (a thin pane) in proportion to transmission × base colour, per channel, and (1 − transmission) × base colour reflects diffusely; hemicube, shadow and sky rays go on through them",
                plural(transmitting, "material"),
            )
        },
    );
    if blend_materials > 0 {
        effect(
            "alpha blend",
            false,
            format!("{}: treated as opaque occluders", plural(blend_materials, "BLEND material")),
        );
    }
    if double_sided_materials > 0 {
        effect(
            "double-sided",
            false,
            format!(
                "{}: each face gathers through its front only; light reaching a back face is absorbed",
                plural(double_sided_materials, "double-sided material")
            ),
        );
    }
    effects
}

/// What the gather and the solve must do: the hemicubes, the sky's outline, the bounces.
fn gather_effects(plan: &Plan, settings: &Settings, reflects: bool) -> Vec<Effect> {
    let (emissive, shining) = (plan.emissive_materials, plan.lights.iter().sum::<usize>());
    let has_sky = settings.has_sky();
    let (gather, emits, bounces, mean_reflectance) = (plan.gather, plan.emits, plan.bounces, plan.mean_reflectance);
    let mut effects = Vec::new();
    let mut effect = |name, on, reason: String| effects.push(Effect { name, on, reason });
    effect(
        "hemicube gather",
        gather,
        if gather {
            let mut why = Vec::new();
            if emissive != 0 {
                why.push("emissive surfaces");
            }
            if has_sky {
                why.push("the sky");
            }
            if reflects && shining != 0 {
                why.push("bounces of the lights");
            }
            format!("carries light from {}", why.join(", "))
        } else if !emits {
            "nothing emits light".into()
        } else {
            "only punctual lights on black surfaces: direct light is the whole answer".into()
        },
    );
    let outline = settings.sky_outline >= 2;
    effect(
        "sky outline",
        gather && has_sky && outline,
        if !gather || !has_sky {
            "no sky: no outline to resolve".into()
        } else if !outline {
            "--sky-outline 0: every hemicube cell casts one ray".into()
        } else {
            let k = settings.sky_outline;
            let rounds = [false, true].iter().any(|&level| settings.interpolation_for(level).spread > 0.0);
            let slivers = if settings.sky_slivers && rounds {
                ", and cells through which the first lattice's texels beside a texel saw slivers of sky,"
            } else {
                ""
            };
            format!("hemicube cells beside the sky's edge{slivers} cast again as {k} × {k} rays: small openings are seen more evenly")
        },
    );
    effect(
        "bounces",
        gather && reflects,
        if !reflects {
            "every surface is black: direct light only".into()
        } else if !gather {
            "nothing to gather, so nothing to bounce".into()
        } else if bounces == u32::MAX {
            "mean reflectance 1: nothing is absorbed, the solve stops when it stalls".into()
        } else {
            format!(
                "mean reflectance {mean_reflectance:.3}: at most {bounces} bounces carry more than the tolerance {:.0e}",
                settings.solve.tolerance
            )
        },
    );
    effects
}

impl Plan {
    /// Records how much of what the texels see leaves the scene (area-weighted hemicube weight).
    pub fn note_openness(&mut self, escaped: f64, gathered: bool, has_sky: bool) {
        let pct = 100.0 * escaped;
        self.openness = Some(if !gathered {
            "not measured: no hemicube was cast".into()
        } else if has_sky {
            format!("{pct:.1} % of what the texels see is sky")
        } else if escaped > 0.01 {
            format!("{pct:.1} % of what the texels see leaves the scene: the scene is open, a --sky would light it")
        } else {
            format!("closed: {pct:.2} % of what the texels see leaves the scene, a sky would hardly matter")
        });
    }

    /// The plan as printed: a heading and one line per effect.
    pub fn lines(&self, input: &str) -> Vec<String> {
        let mut v = vec![format!("plan for {input}:")];
        for e in &self.effects {
            v.push(format!("  {:<18} {:<4} {}", e.name, if e.on { "on" } else { "off" }, e.reason));
        }
        v
    }
}
