// SPDX-License-Identifier: GPL-3.0-or-later
//
// Flamenco job type "caustic-bake": bake the caustic of a Blender scene into an EXR sequence with
// caustic_addon's command line, in chunks of frames spread over the Workers.
//
// Each task runs, on a Worker,
//     {caustic_python} -m caustic_addon caustics BLENDFILE --frames CHUNK --out OUTPUT [--rays N] [--size N]
// where {caustic_python} is a Manager variable (like {blender} for render jobs): a Python that can
// import bpy and caustic_addon on that Worker's platform. The command line reads the roles and
// the settings from the scene's Caustics panel (the flags replace the ray grid and texture size
// when they are not 0), writes every frame atomically (a file is complete or absent) and skips
// frames whose file exists, so a requeued or repeated task only bakes what is missing.
// Install notes: contrib/flamenco/README.md.

const JOB_TYPE = {
    label: "Caustic Bake",
    description: "Bake the caustic of the scene's glass, light and receiver into an EXR sequence (caustic_addon)",
    settings: [
        { key: "frames", type: "string", required: true,
          eval: "f'{C.scene.frame_start}-{C.scene.frame_end}'",
          evalInfo: { showLinkButton: true, description: "Scene frame range" },
          description: "Frame range to bake. Examples: '47', '1-48', '3, 5-10, 47-327'" },
        { key: "chunk_size", type: "int32", default: 8, propargs: { min: 1 }, visible: "submission",
          description: "Number of frames one task bakes (one process start per task)" },
        { key: "rays", type: "int32", default: 0, propargs: { min: 0 }, visible: "submission",
          description: "Ray grid is N x N rays (0: the scene's Ray Grid setting)" },
        { key: "size", type: "int32", default: 0, propargs: { min: 0 }, visible: "submission",
          description: "Texture is N x N texels (0: the scene's Texture Size setting)" },
        { key: "output", type: "string", subtype: "file_path", required: true, visible: "submission",
          eval: "str(Path(bpy.path.abspath('//caustics'), jobname, 'caustics.####.exr'))",
          description: "EXR sequence to write; '####' becomes the zero-padded frame number (e.g. /render/shot/caustics.####.exr)" },
        { key: "blendfile", type: "string", required: true, visible: "web",
          description: "Path of the .blend file to bake" },
    ]
};

function compileJob(job) {
    const settings = job.settings;
    const output = `${settings.output}`;
    if (output.indexOf("#") < 0) {
        throw `The output "${output}" has no '####' for the frame number.`;
    }
    if (!output.toLowerCase().endsWith(".exr")) {
        throw `The output "${output}" must be an .exr file pattern.`;
    }
    const extra = [];
    if (settings.rays > 0) {
        extra.push("--rays", `${settings.rays}`);
    }
    if (settings.size > 0) {
        extra.push("--size", `${settings.size}`);
    }
    for (const chunk of frameChunker(settings.frames, settings.chunk_size)) {
        const task = author.Task(`caustics-${chunk}`, "blender");
        task.addCommand(author.Command("exec", {
            exe: "{caustic_python}",
            args: ["-m", "caustic_addon", "caustics", settings.blendfile,
                   "--frames", chunk, "--out", output].concat(extra),
        }, frameCount(chunk)));
        job.addTask(task);
    }
}
