# Wires a bake's lightmaps into a glTF scene on import in Godot 4 (not run here).
# Select the baked .gltf in Godot's FileSystem dock, Import tab → Import Script: this file, then
# Reimport. Every mesh surface whose material bake's report.json names gets a ShaderMaterial of
# bake_lightmap.gdshader with its lightmap (lightmaps/<material>.exr beside the .gltf, imported by
# Godot as a linear HDR texture), its base colour and texture, metallic, roughness and emission.
@tool
extends EditorScenePostImport

const SHADER := preload("res://tools/godot/bake_lightmap.gdshader")

func _post_import(scene: Node) -> Object:
	var folder := get_source_file().get_base_dir()
	var report := _read_report(folder.path_join("report.json"))
	if report.is_empty():
		push_error("bake: no report.json beside %s" % get_source_file())
		return scene
	var intensity := 1.0 if report.get("units", "irradiance") == "irradiance" else PI
	var lightmaps := {}
	for m in report.get("materials", []):
		lightmaps[m["name"]] = folder.path_join(m["lightmap"])
	_wire(scene, lightmaps, intensity)
	return scene

func _read_report(path: String) -> Dictionary:
	var file := FileAccess.open(path, FileAccess.READ)
	if file == null:
		return {}
	var parsed = JSON.parse_string(file.get_as_text())
	return parsed if parsed is Dictionary else {}

func _wire(node: Node, lightmaps: Dictionary, intensity: float) -> void:
	if node is MeshInstance3D and node.mesh != null:
		for s in node.mesh.get_surface_count():
			var old := node.mesh.surface_get_material(s)
			if old == null or not lightmaps.has(old.resource_name):
				continue
			var m := ShaderMaterial.new()
			m.shader = SHADER
			m.resource_name = old.resource_name
			m.set_shader_parameter("lightmap", load(lightmaps[old.resource_name]))
			m.set_shader_parameter("lightmap_intensity", intensity)
			if old is BaseMaterial3D:
				m.set_shader_parameter("albedo_color", old.albedo_color)
				m.set_shader_parameter("has_albedo_texture", old.albedo_texture != null)
				if old.albedo_texture != null:
					m.set_shader_parameter("albedo_texture", old.albedo_texture)
				m.set_shader_parameter("metallic", old.metallic)
				m.set_shader_parameter("roughness", old.roughness)
				if old.emission_enabled:
					m.set_shader_parameter("emission_color", old.emission * old.emission_energy_multiplier)
			node.mesh.surface_set_material(s, m)
	for child in node.get_children():
		_wire(child, lightmaps, intensity)
