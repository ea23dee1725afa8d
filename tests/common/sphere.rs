//! The probe-lit sphere that the viewer and the Bevy tool draw: where it goes in a bake of the
//! Cornell box with `--probes 150`, where its centre lands in the preview's camera, and what a
//! renderer should show there.

use glam::Vec3;
use serde_json::Value;
use std::path::Path;

/// The sphere on grid node (2, 1, 2) of `work`'s probes, in front of the Cornell box's short
/// block, seen by report.json's preview camera.
pub struct Sphere {
    /// Its centre: the node.
    pub centre: Vec3,
    /// The node's probe.
    pub sh: [[f32; 3]; 9],
    /// Unit vector from the centre to the camera: the normal at the centre's pixel.
    pub towards_eye: Vec3,
    /// The preview's exposure.
    pub exposure: f32,
    view: Value,
}

impl Sphere {
    pub fn of(work: &Path) -> Sphere {
        let read = |f: &str| -> Value { serde_json::from_slice(&std::fs::read(work.join(f)).unwrap()).unwrap() };
        let (set, report) = (read("probes.json"), read("report.json"));
        let g = &set["grid"];
        let node = |a: usize, i: f64| g["origin"][a].as_f64().unwrap() + i * g["spacing"].as_f64().unwrap();
        let centre = glam::DVec3::new(node(0, 2.0), node(1, 1.0), node(2, 2.0)).as_vec3();
        let k = g["index"][2 + 4 * (1 + 4 * 2)].as_i64().unwrap();
        assert!(k >= 0, "node (2, 1, 2) was dropped");
        let sh = serde_json::from_value(set["probes"][k as usize]["sh"].clone()).unwrap();
        let view = report["pictures"]["preview"]["view"].clone();
        let eye = vec3(&view["position"]);
        let exposure = report["pictures"]["preview"]["exposure"].as_f64().unwrap() as f32;
        Sphere { centre, sh, towards_eye: (eye - centre).normalize(), exposure, view }
    }

    /// The centre as `x,y,z`.
    pub fn at(&self) -> String {
        format!("{},{},{}", self.centre.x, self.centre.y, self.centre.z)
    }

    /// The mean of the 3 × 3 pixels round the centre's projection in `picture`, and that pixel.
    pub fn centre_pixels(&self, picture: &image::RgbImage) -> ([f32; 3], (f32, f32)) {
        let (eye, right, up, back) =
            (vec3(&self.view["position"]), vec3(&self.view["right"]), vec3(&self.view["up"]), vec3(&self.view["back"]));
        let yfov = self.view["projection"]["perspective"]["yfov"].as_f64().unwrap() as f32;
        let (w, h) = (picture.width() as f32, picture.height() as f32);
        let d = self.centre - eye;
        let (x, y, z) = (d.dot(right), d.dot(up), -d.dot(back));
        let t = (yfov / 2.0).tan();
        let (px, py) = ((0.5 + x / (z * t * w / h) / 2.0) * w, (0.5 - y / (z * t) / 2.0) * h);
        let mut got = [0.0f32; 3];
        for dy in -1..=1 {
            for dx in -1..=1 {
                let p = picture.get_pixel((px as i32 + dx) as u32, (py as i32 + dy) as u32);
                for c in 0..3 {
                    got[c] += p[c] as f32 / 9.0;
                }
            }
        }
        (got, (px, py))
    }

    /// What a 0.8 grey surface sending `radiance` (E/π) shows at the preview's exposure, 8-bit sRGB.
    pub fn shown(&self, radiance: Vec3) -> [f32; 3] {
        (radiance * 0.8 * self.exposure).to_array().map(|c| {
            let c = c.clamp(0.0, 1.0);
            255.0 * if c <= 0.003_130_8 { 12.92 * c } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 }
        })
    }

    /// Panics unless `got` is `want` within 3 levels and 3 %.
    pub fn check(&self, what: &str, got: [f32; 3], want: [f32; 3]) {
        eprintln!("{what}: the probe-lit sphere's centre {got:?} against {want:?}");
        for c in 0..3 {
            assert!(
                (got[c] - want[c]).abs() <= 3.0 + 0.03 * want[c],
                "{what}, channel {c}: {} against {}",
                got[c],
                want[c]
            );
        }
        assert!(want.iter().all(|&c| c > 20.0), "{what}: the probe is dark: {want:?}");
    }
}

fn vec3(v: &Value) -> Vec3 {
    Vec3::new(v[0].as_f64().unwrap() as f32, v[1].as_f64().unwrap() as f32, v[2].as_f64().unwrap() as f32)
}
