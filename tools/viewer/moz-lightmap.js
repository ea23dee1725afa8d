// MOZ_lightmap for three.js's GLTFLoader: the plugin to copy into a three.js app.
//
//   import { MozLightmap } from './moz-lightmap.js';
//   const loader = new GLTFLoader();
//   loader.register((parser) => new MozLightmap(parser));
//
// Every material with `extensions.MOZ_lightmap = {index, texCoord, intensity}` gets its lightmap
// as `material.lightMap` (read through UV set `texCoord`, TEXCOORD_1 in a bake) with
// `lightMapIntensity = intensity`. An EXR lightmap (bake's default output) is decoded by three's
// EXRLoader into a half-float texture (linear values); a PNG one (`bake --web`, sRGB-encoded 8-bit)
// goes through the ordinary texture loader and is decoded to linear. Both are read with the
// image's top row at v = 0
// (glTF's UV convention, as for every glTF texture), bilinear, without mipmaps, clamped at the
// edges.
//
// three.js since r155 treats lightMap × lightMapIntensity as irradiance: a lit material shows
// albedo × it / π, which is what `bake --units irradiance` (the default) stores.
import { ClampToEdgeWrapping, HalfFloatType, LinearFilter, LinearSRGBColorSpace, LoaderUtils, SRGBColorSpace } from 'three';
import { EXRLoader } from 'three/addons/loaders/EXRLoader.js';

export class MozLightmap {
  constructor(parser) {
    this.parser = parser;
    this.name = 'MOZ_lightmap';
    this.cache = new Map();
  }

  async extendMaterialParams(materialIndex, params) {
    const ext = this.parser.json.materials[materialIndex].extensions?.[this.name];
    if (!ext) return;
    const texture = await this.lightmap(ext.index);
    // Several materials may share a page (bake --atlas shared) but read it through other UV sets.
    const own = texture.clone();
    own.channel = ext.texCoord ?? 0;
    params.lightMap = own;
    params.lightMapIntensity = ext.intensity ?? 1;
  }

  lightmap(index) {
    if (!this.cache.has(index)) this.cache.set(index, this.load(index));
    return this.cache.get(index);
  }

  async load(index) {
    const json = this.parser.json;
    const image = json.images[json.textures[index].source];
    const uri = image.uri ?? '';
    const exr = image.mimeType === 'image/x-exr' || /\.exr$/i.test(uri);
    let texture;
    if (exr) {
      const url = LoaderUtils.resolveURL(uri, this.parser.options.path);
      texture = await new EXRLoader(this.parser.options.manager).setDataType(HalfFloatType).loadAsync(url);
      // EXRLoader leaves the file's bottom row first (for environment maps); glTF reads an
      // image's top row at v = 0, so the rows are put back in the file's order.
      const { data, width, height } = texture.image;
      const row = data.length / height;
      const flipped = new data.constructor(data.length);
      for (let y = 0; y < height; y++) flipped.set(data.subarray(y * row, (y + 1) * row), (height - 1 - y) * row);
      texture.image = { data: flipped, width, height };
      texture.colorSpace = LinearSRGBColorSpace;
    } else {
      // bake --web writes 8-bit PNGs sRGB-encoded (finer steps in the dark, where the eye looks):
      // decoded to linear irradiance like a base colour texture.
      texture = await this.parser.loadTexture(index);
      texture.colorSpace = SRGBColorSpace;
    }
    texture.flipY = false;
    texture.minFilter = LinearFilter;
    texture.magFilter = LinearFilter;
    texture.generateMipmaps = false;
    texture.wrapS = texture.wrapT = ClampToEdgeWrapping;
    texture.needsUpdate = true;
    return texture;
  }
}
