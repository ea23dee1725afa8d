//! Light groups (`--light-groups`): one lightmap set per group of light sources, from the one set
//! of form-factor rows, so that an engine mixes them at run time (day and night, switchable lamps,
//! a flickering fire).
//!
//! Radiosity is linear in what emits: B = E + ρ·F·B, with E the exitance of emissive surfaces and
//! ρ times the direct light of punctual lights and the sky. Split E into the groups' parts,
//! E = Σ E_g, and the solution splits the same way, B = Σ B_g. Each group's right-hand side goes
//! through the very steps of the full solve ([`crate::solve::replay`]: the same sweeps, the same
//! extrapolation and Chebyshev weights), so the groups of a material sum to its full lightmap
//! (to float rounding, and where no over-relaxed step was clamped at zero), and a group that holds
//! every source gives the full lightmap's bits. Groups share each sweep's gather
//! ([`crate::formfactor::Caster::gather_all_many`]): every row is decoded once for all of them.
//!
//! By default every shining `KHR_lights_punctual` light is a group (named by the light; the nodes
//! that place one light share it), every emissive material that some primitive uses is a group
//! (named by the material), and the sky (`--sky`, `--sky-exr`) is the group `sky`. A node's or a
//! material's `extras.bake_group` string names the group its light or emission joins instead;
//! sources of one name form one group. Names are made file-safe (characters other than letters,
//! digits, `-` and `_` become `_`).

use crate::scene::Scene;

/// One group of light sources.
#[derive(Clone, Debug, PartialEq)]
pub struct Group {
    /// File-safe name (`lightmaps/<material>.<name>.exr`).
    pub name: String,
    /// What it holds, for the report: `light <name>`, `material <name>`, `sky`.
    pub sources: Vec<String>,
    /// Indices into `Scene::lights`.
    pub lights: Vec<usize>,
    /// Per material (index into `Scene::materials`): whether its emission belongs to the group.
    pub materials: Vec<bool>,
    /// Whether the sky belongs to it.
    pub sky: bool,
}

fn file_safe(s: &str) -> String {
    let s: String =
        s.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
    if s.is_empty() {
        "_".into()
    } else {
        s
    }
}

/// `extras.bake_group` of a JSON object, if it is a non-empty string.
fn bake_group(v: &serde_json::Value) -> Option<String> {
    v.pointer("/extras/bake_group").and_then(|g| g.as_str()).filter(|g| !g.is_empty()).map(str::to_string)
}

/// The scene's light groups, in the order their first source appears (lights, then emissive
/// materials, then the sky).
pub fn groups(scene: &Scene, has_sky: bool) -> Vec<Group> {
    let mut out: Vec<Group> = Vec::new();
    let n_mat = scene.materials.len();
    let mut join = |name: String, source: String, light: Option<usize>, material: Option<usize>, sky: bool| {
        let name = file_safe(&name);
        let g = match out.iter().position(|g| g.name == name) {
            Some(k) => &mut out[k],
            None => {
                out.push(Group {
                    name,
                    sources: Vec::new(),
                    lights: Vec::new(),
                    materials: vec![false; n_mat],
                    sky: false,
                });
                out.last_mut().expect("just pushed")
            }
        };
        if !g.sources.contains(&source) {
            g.sources.push(source);
        }
        g.lights.extend(light);
        if let Some(m) = material {
            g.materials[m] = true;
        }
        g.sky |= sky;
    };
    let lights_json = scene.json.pointer("/extensions/KHR_lights_punctual/lights");
    for (i, l) in scene.lights.iter().enumerate() {
        if l.intensity.max_element() <= 0.0 {
            continue;
        }
        let own = lights_json
            .and_then(|ls| ls.get(l.light))
            .and_then(|d| d.get("name"))
            .and_then(|n| n.as_str())
            .map_or_else(|| format!("light{}", l.light), str::to_string);
        let name = scene.json.get("nodes").and_then(|n| n.get(l.node)).and_then(bake_group).unwrap_or(own.clone());
        join(name, format!("light {own}"), Some(i), None, false);
    }
    let used: Vec<bool> = (0..n_mat).map(|m| scene.instances.iter().any(|i| i.material == m)).collect();
    for (m, mat) in scene.materials.iter().enumerate() {
        if !used[m] || mat.emission.max_element() <= 0.0 {
            continue;
        }
        let doc = mat.gltf_index.and_then(|k| scene.json.get("materials").and_then(|ms| ms.get(k)));
        let name = doc.and_then(bake_group).unwrap_or(mat.name.clone());
        join(name, format!("material {}", mat.name), None, Some(m), false);
    }
    if has_sky {
        join("sky".into(), "sky".into(), None, None, true);
    }
    out
}

/// The plan's line for light groups: the groups and what each holds, or that one lightmap set is
/// baked.
pub fn plan_effect(groups: Option<&[Group]>) -> crate::plan::Effect {
    let reason = match groups {
        Some([]) => "--light-groups, but nothing in the scene emits light".to_string(),
        Some(gs) => {
            let each: Vec<String> = gs.iter().map(|g| format!("{} ({})", g.name, g.sources.join(", "))).collect();
            format!("{} group(s), a lightmap each per material, through the same solve: {}", gs.len(), each.join("; "))
        }
        None => "one lightmap per material (--light-groups bakes one per light, emissive material and the sky)".into(),
    };
    crate::plan::Effect { name: "light groups", on: groups.is_some_and(|g| !g.is_empty()), reason }
}

/// `lightmaps/<x>.exr` → `lightmaps/<x>.<group>.exr`.
pub fn file_of(lightmap_file: &str, group: &str) -> String {
    match lightmap_file.strip_suffix(".exr") {
        Some(stem) => format!("{stem}.{group}.exr"),
        None => format!("{lightmap_file}.{group}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_become_file_safe_and_group_files_sit_beside_the_lightmap() {
        assert_eq!(file_safe("Lamp 1/a.b"), "Lamp_1_a_b");
        assert_eq!(file_safe(""), "_");
        assert_eq!(file_of("lightmaps/floor.exr", "sky"), "lightmaps/floor.sky.exr");
    }
}
