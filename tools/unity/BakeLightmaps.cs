// A bake's lightmaps in Unity (not run here: Unity does not run on this machine).
// Import the baked glTF with a glTF importer (glTFast or UnityGLTF: both put TEXCOORD_1 in the
// mesh's second UV channel, which Unity's lightmaps read), import lightmaps/*.exr with Texture
// Type "Lightmap", add this component to the imported scene's root, drag report.json in as
// `report` and the EXRs into `lightmaps` in report.json's material order, and bake with
// `--units radiance` (Unity shades albedo × lightmap, without the 1/π). On Awake it fills
// LightmapSettings.lightmaps with one LightmapData per material and points every renderer of a
// baked material at its own, with the full rectangle (lightmapScaleOffset (1, 1, 0, 0)): each
// material's lightmap covers its own atlas. Lights baked "indirect" keep their Mixed mode in
// Unity ("Baked Indirect"); the --shadowmask PNGs go in LightmapData.shadowMask. A renderer has
// one lightmap: a mesh whose primitives use several materials needs `--atlas shared` with all of
// them on one page (or one renderer per material, as glTFast imports primitives).
using System;
using System.Collections.Generic;
using UnityEngine;

public class BakeLightmaps : MonoBehaviour
{
    public TextAsset report;
    public Texture2D[] lightmaps;
    public Texture2D[] shadowmasks;

    [Serializable] class Material { public string name; public string lightmap; public string shadowmask; }
    [Serializable] class Report { public string units; public Material[] materials; }

    void Awake()
    {
        var r = JsonUtility.FromJson<Report>(report.text);
        if (r.units != "radiance")
            Debug.LogWarning("bake: Unity reads lightmaps as radiance; bake with --units radiance");
        var data = new LightmapData[r.materials.Length];
        var index = new Dictionary<string, int>();
        for (int i = 0; i < r.materials.Length; i++)
        {
            data[i] = new LightmapData { lightmapColor = i < lightmaps.Length ? lightmaps[i] : null };
            if (shadowmasks != null && i < shadowmasks.Length) data[i].shadowMask = shadowmasks[i];
            index[r.materials[i].name] = i;
        }
        LightmapSettings.lightmaps = data;
        foreach (var renderer in GetComponentsInChildren<MeshRenderer>())
        {
            var m = renderer.sharedMaterial;
            // glTF importers keep the glTF material's name.
            if (m != null && index.TryGetValue(m.name.Replace(" (Instance)", ""), out int i))
            {
                renderer.lightmapIndex = i;
                renderer.lightmapScaleOffset = new Vector4(1, 1, 0, 0);
            }
        }
    }
}
