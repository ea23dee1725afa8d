//! Baked lightmaps in Bevy: [`MozLightmapPlugin`] reads a bake's `MOZ_lightmap` while Bevy's glTF
//! loader spawns the scene and gives every mesh of a baked material its [`Lightmap`].
//!
//! ```ignore
//! App::new()
//!     .add_plugins((DefaultPlugins, MozLightmapPlugin))
//!     .add_systems(Startup, |mut commands: Commands, assets: Res<AssetServer>| {
//!         commands.spawn(SceneRoot(assets.load(GltfAssetLabel::Scene(0).from_asset("baked/level.gltf"))));
//!     });
//! ```
//!
//! * The lightmap EXRs are read by this plugin's own loader, not by Bevy's (which needs its `exr`
//!   feature and makes `Rgba32Float`, a format wgpu filters only where the adapter offers
//!   `FLOAT32_FILTERABLE`): it makes `Rgba16Float` images, which every adapter filters, with a
//!   linear sampler and no mipmaps (mipmaps would bleed across charts).
//! * Each mesh of a material with `MOZ_lightmap` gets `Lightmap { image, uv_rect: (0, 0)–(1, 1),
//!   bicubic_sampling: false }` (one image per material, or per page with `--atlas shared`: the
//!   material names the page and its UVs already address it whole), and its material's
//!   `lightmap_exposure` becomes `MOZ_lightmap.intensity / π`: Bevy multiplies a lightmap texel by
//!   the diffuse colour alone, so it reads outgoing radiance; a texel × intensity is irradiance,
//!   and a white surface under irradiance H sends H/π.

use bevy::asset::io::Reader;
use bevy::asset::{AssetLoader, LoadContext, RenderAssetUsages};
use bevy::gltf::extensions::{ErasedGltfExtensionHandler, GltfExtensionHandler, GltfExtensionHandlers};
use bevy::gltf::gltf;
use bevy::image::{ImageLoaderSettings, ImageSampler};
use bevy::pbr::Lightmap;
use bevy::prelude::*;
use bevy::reflect::TypePath;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat};
use std::collections::HashMap;

/// Gives the meshes of a bake's lightmapped materials their lightmaps (see the crate docs).
pub struct MozLightmapPlugin;

impl Plugin for MozLightmapPlugin {
    fn build(&self, app: &mut App) {
        app.register_type::<LightmapExposure>();
        app.register_asset_loader(LightmapExrLoader);
        app.world_mut()
            .resource_mut::<GltfExtensionHandlers>()
            .0
            .write_blocking()
            .push(Box::new(MozLightmap::default()));
        app.add_systems(Update, set_lightmap_exposure);
    }
}

/// The `lightmap_exposure` a mesh's material takes: `MOZ_lightmap.intensity / π`.
#[derive(Component, Reflect, Clone, Copy, Default)]
#[reflect(Component, Default, Clone)]
pub struct LightmapExposure(pub f32);

/// Sets each lightmapped material's `lightmap_exposure` once its mesh is spawned.
fn set_lightmap_exposure(
    meshes: Query<(&MeshMaterial3d<StandardMaterial>, &LightmapExposure), Added<LightmapExposure>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
) {
    for (material, exposure) in &meshes {
        if let Some(mut m) = materials.get_mut(&material.0) {
            m.lightmap_exposure = exposure.0;
        }
    }
}

/// The glTF extension handler: per load, texture index → its image's URI.
#[derive(Default, Clone)]
struct MozLightmap {
    images: HashMap<usize, String>,
}

impl GltfExtensionHandler for MozLightmap {
    fn dyn_clone(&self) -> Box<dyn ErasedGltfExtensionHandler> {
        Box::new(self.clone())
    }

    fn on_root(&mut self, _: &mut LoadContext<'_>, gltf: &gltf::Gltf, _: &bevy::gltf::GltfLoaderSettings) {
        self.images = gltf
            .textures()
            .filter_map(|t| match t.source().source() {
                ::gltf::image::Source::Uri { uri, .. } => Some((t.index(), uri.to_string())),
                ::gltf::image::Source::View { .. } => None,
            })
            .collect();
    }

    fn on_spawn_mesh_and_material(
        &mut self,
        load_context: &mut LoadContext<'_>,
        _primitive: &gltf::Primitive,
        _mesh: &gltf::Mesh,
        material: &gltf::Material,
        entity: &mut EntityWorldMut,
        _material_label: &str,
    ) {
        let Some(ext) = material.extension_value("MOZ_lightmap") else { return };
        let Some(uri) = ext.get("index").and_then(|i| i.as_u64()).and_then(|i| self.images.get(&(i as usize))) else {
            return;
        };
        let intensity = ext.get("intensity").and_then(|i| i.as_f64()).unwrap_or(1.0) as f32;
        let uri = percent_decoded(uri);
        let Ok(path) = load_context.path().resolve_embed_str(&uri) else { return };
        let image = load_context.load::<Image>(path);
        entity.insert((
            Lightmap { image, uv_rect: Rect::new(0.0, 0.0, 1.0, 1.0), bicubic_sampling: false },
            LightmapExposure(intensity / std::f32::consts::PI),
        ));
    }
}

/// A URI's `%xx` escapes decoded (bake writes material names escaped).
fn percent_decoded(uri: &str) -> String {
    let b = uri.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        match (b[i], b.get(i + 1).copied().and_then(hex), b.get(i + 2).copied().and_then(hex)) {
            (b'%', Some(h), Some(l)) => {
                out.push((h * 16 + l) as u8);
                i += 3;
            }
            (c, _, _) => {
                out.push(c);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Reads a lightmap EXR into an `Rgba16Float` image (linear, bilinear, no mipmaps).
#[derive(TypePath)]
pub struct LightmapExrLoader;

impl AssetLoader for LightmapExrLoader {
    type Asset = Image;
    // The glTF loader asks for its textures with image settings: they are taken and left unread.
    type Settings = ImageLoaderSettings;
    type Error = std::io::Error;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        _: &ImageLoaderSettings,
        _: &mut LoadContext<'_>,
    ) -> Result<Image, Self::Error> {
        let mut bytes = Vec::new();
        reader.read_to_end(&mut bytes).await?;
        let (w, h, rgba) = read_exr(&bytes).map_err(std::io::Error::other)?;
        let data: Vec<u8> = rgba.iter().flat_map(|v| half::f16::from_f32(*v).to_le_bytes()).collect();
        let size = Extent3d { width: w as u32, height: h as u32, depth_or_array_layers: 1 };
        let mut image =
            Image::new(size, TextureDimension::D2, data, TextureFormat::Rgba16Float, RenderAssetUsages::RENDER_WORLD);
        image.sampler = ImageSampler::linear();
        Ok(image)
    }

    fn extensions(&self) -> &[&str] {
        &["exr"]
    }
}

/// An EXR's first RGBA layer: width, height and the pixels row by row from the top, four floats
/// each (alpha 1 where the file has none).
pub fn read_exr(bytes: &[u8]) -> Result<(usize, usize, Vec<f32>), String> {
    use exr::prelude::*;
    let img = read()
        .no_deep_data()
        .largest_resolution_level()
        .rgba_channels(
            |r: Vec2<usize>, _| (r.0, r.1, vec![0f32; r.0 * r.1 * 4]),
            |(w, _, px): &mut (usize, usize, Vec<f32>), Vec2(x, y), (r, g, b, a): (f32, f32, f32, f32)| {
                px[(y * *w + x) * 4..(y * *w + x) * 4 + 4].copy_from_slice(&[r, g, b, a]);
            },
        )
        .first_valid_layer()
        .all_attributes()
        .from_buffered(std::io::Cursor::new(bytes))
        .map_err(|e| e.to_string())?;
    Ok(img.layer_data.channel_data.pixels)
}
