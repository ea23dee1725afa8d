// A bake's lightmap in Godot 4 (not run here: Godot 4 is not packaged for this machine's Debian).
// Godot's StandardMaterial3D has no light-map slot: lightmapped light reaches a mesh through
// LightmapGI's own data, or through a shader such as this one, which reads the bake's EXR on UV2
// (Godot's glTF importer puts TEXCOORD_1 there) and adds albedo × texel × intensity / π as the
// surface's emission, so Godot's own lights still add their direct light on top (a light baked
// "indirect" is then drawn once). Set the environment's ambient light to black, or it is added
// twice. bake_import.gd wires it to every baked material on import.
shader_type spatial;

uniform vec4 albedo_color : source_color = vec4(1.0);
uniform sampler2D albedo_texture : source_color, filter_linear_mipmap, repeat_enable;
uniform bool has_albedo_texture = false;
uniform sampler2D lightmap : hint_default_black, filter_linear, repeat_disable;
// MOZ_lightmap.intensity: 1 for --units irradiance, π for --units radiance.
uniform float lightmap_intensity = 1.0;
uniform float metallic = 0.0;
uniform float roughness = 1.0;
uniform vec3 emission_color : source_color = vec3(0.0);

void fragment() {
	vec4 base = albedo_color;
	if (has_albedo_texture) {
		base *= texture(albedo_texture, UV);
	}
	ALBEDO = base.rgb;
	METALLIC = metallic;
	ROUGHNESS = roughness;
	vec3 irradiance = texture(lightmap, UV2).rgb * lightmap_intensity;
	// A Lambertian surface of reflectance ρ under irradiance H sends ρ·H/π.
	EMISSION = base.rgb * (1.0 - metallic) * irradiance / PI + emission_color;
}
