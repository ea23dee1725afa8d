// Writes a compressed twin of a glTF scene with glTF Transform, the encoders production pipelines
// use (tests/compressed.rs bakes each twin beside its original and compares the lightmaps).
//
// Usage: node tools/twins.mjs KIND IN OUT   (after `cd tools && npm install` of the packages
// .ci/run names: @gltf-transform/cli, ktx2-encoder)
//
// KIND:
//   plain             the input as glTF Transform decodes it (meshopt, Draco), written uncompressed
//   meshopt-lossless  EXT_meshopt_compression on the data as it is (no quantisation, no filters:
//                     the meshopt codecs are lossless on bytes)
//   meshopt           what `gltf-transform meshopt` writes: reordered, quantised (positions 14
//                     bits, normals 8, texture coordinates 16 here, 12 by default) and filtered
//   draco             what `gltf-transform draco` writes: welded, KHR_draco_mesh_compression with
//                     its quantisation (positions 14 bits, normals 10, texture coordinates 16 here)
//   webp-lossless     every PNG/JPEG texture as lossless WebP (EXT_texture_webp), transparent
//                     pixels' colour kept
//   webp              every texture as lossy WebP at quality 90
//   ktx2-uastc        every texture as KTX2 UASTC (KHR_texture_basisu), without mipmaps
//   ktx2-etc1s        every texture as KTX2 ETC1S (KHR_texture_basisu), without mipmaps
import { NodeIO } from '@gltf-transform/core';
import { ALL_EXTENSIONS, EXTMeshoptCompression, EXTTextureWebP, KHRDracoMeshCompression } from '@gltf-transform/extensions';
import { meshopt, draco, textureCompress, unpartition } from '@gltf-transform/functions';
import { MeshoptEncoder, MeshoptDecoder } from 'meshoptimizer';
import draco3d from 'draco3dgltf';
import sharp from 'sharp';

const [kind, input, output] = process.argv.slice(2);
// Texture coordinates keep 16 bits instead of 12: a lightmap layout in TEXCOORD_1 then moves by
// under 1/60 of a texel at 1024 texels and stays the layout a re-bake keeps.
const TEXCOORD_BITS = 16;
if (!output) {
  console.error('usage: node tools/twins.mjs KIND IN OUT');
  process.exit(2);
}
await MeshoptEncoder.ready;
await MeshoptDecoder.ready;
const io = new NodeIO().registerExtensions(ALL_EXTENSIONS).registerDependencies({
  'meshopt.encoder': MeshoptEncoder,
  'meshopt.decoder': MeshoptDecoder,
  'draco3d.encoder': await draco3d.createEncoderModule(),
  'draco3d.decoder': await draco3d.createDecoderModule(),
});
const doc = await io.read(input);
switch (kind) {
  case 'plain':
    // The input's geometry as glTF Transform decodes it, written without compression.
    for (const ext of doc.getRoot().listExtensionsUsed()) {
      if (['EXT_meshopt_compression', 'KHR_draco_mesh_compression'].includes(ext.extensionName)) ext.dispose();
    }
    break;
  case 'meshopt-lossless':
    doc
      .createExtension(EXTMeshoptCompression)
      .setRequired(true)
      .setEncoderOptions({ method: EXTMeshoptCompression.EncoderMethod.QUANTIZE });
    break;
  case 'meshopt':
    await doc.transform(meshopt({ encoder: MeshoptEncoder, level: 'high', quantizeTexcoord: TEXCOORD_BITS }));
    break;
  case 'draco':
    await doc.transform(draco({ method: 'edgebreaker', quantizeTexcoord: TEXCOORD_BITS }));
    doc.createExtension(KHRDracoMeshCompression).setRequired(true);
    break;
  case 'webp-lossless':
    // sharp itself, with `exact`: WebP's lossless mode otherwise drops the colour of transparent
    // pixels, which an opaque material still shows.
    for (const t of doc.getRoot().listTextures()) {
      t.setImage(new Uint8Array(await sharp(t.getImage()).webp({ lossless: true, exact: true }).toBuffer()));
      t.setMimeType('image/webp');
      t.setURI(t.getURI().replace(/\.(png|jpe?g)$/i, '.webp'));
    }
    doc.createExtension(EXTTextureWebP).setRequired(true);
    break;
  case 'webp':
    await doc.transform(textureCompress({ encoder: sharp, targetFormat: 'webp', quality: 90 }));
    break;
  case 'ktx2-uastc':
  case 'ktx2-etc1s': {
    const { ktx2 } = await import('ktx2-encoder/gltf-transform');
    const imageDecoder = async (buffer) => {
      const { data, info } = await sharp(buffer).ensureAlpha().raw().toBuffer({ resolveWithObject: true });
      return { data: new Uint8Array(data), width: info.width, height: info.height };
    };
    await doc.transform(ktx2({ isUASTC: kind === 'ktx2-uastc', generateMipmap: false, imageDecoder }));
    for (const ext of doc.getRoot().listExtensionsUsed()) {
      if (ext.extensionName === 'KHR_texture_basisu') ext.setRequired(true);
    }
    break;
  }
  default:
    console.error(`unknown kind ${kind}`);
    process.exit(2);
}
// A .glb holds one buffer.
if (output.endsWith('.glb')) await doc.transform(unpartition());
await io.write(output, doc);
