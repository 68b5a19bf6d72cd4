//! Vulkan validation (`ZLIK_VULKAN_VALIDATION=1`): the Khronos validation layer checks
//! every Vulkan call wgpu makes, catching out-of-spec usage that lavapipe tolerates
//! and a real driver may not (docs/reliability.md, "GPU"). wgpu reports the layer's
//! messages through `log` (target `wgpu_hal::vulkan…`); the library's logger hands
//! error-severity ones here, and the next `GpuBackend::check` (every flush and
//! read-back) turns them into an `Error::Gpu`, so a test or a run fails on the first.
//! Needs the layer installed (Debian: `vulkan-validationlayers`, from
//! `scripts/install_deps.sh`) and a logger: the CLI's and the Python module's, or
//! `zlik::logger::init()` in a test.
use std::sync::Mutex;

/// Messages that are the layer's mistake, not ours: (message ID, text it must also
/// contain, why). Debian's layer (1.3.239) is older than Mesa's Vulkan (1.4) and naga.
const ALLOWED: &[(&str, &str, &str)] = &[(
    "UNASSIGNED-CoreValidation-Shader-InconsistentSpirv",
    "Invalid source language operand: 10",
    "naga marks its SPIR-V as compiled from WGSL (OpSource, source language 10), which \
     SPIR-V added after the SPIRV-Tools inside this layer; naga validates the module \
     before it writes SPIR-V",
)];

struct Log {
    messages: Vec<String>,
    /// Allowed messages seen: proof that the layer runs and its messages reach us.
    allowed: usize,
    /// The last message was allowed: its continuation lines go too.
    skipping: bool,
}

static LOG: Mutex<Log> = Mutex::new(Log { messages: Vec::new(), allowed: 0, skipping: false });

/// Whether this process asked for validation.
pub fn enabled() -> bool {
    std::env::var("ZLIK_VULKAN_VALIDATION").is_ok_and(|v| v == "1")
}

/// The layer's manifest where the Vulkan loader looks for it (`VK_LAYER_PATH`,
/// `VK_ADD_LAYER_PATH`, then the system folders): wgpu carries on silently without the
/// layer, which would pass every check unchecked.
pub fn layer_manifest() -> Option<std::path::PathBuf> {
    let from_env = ["VK_LAYER_PATH", "VK_ADD_LAYER_PATH"]
        .iter()
        .filter_map(|v| std::env::var(v).ok())
        .flat_map(|v| v.split(':').map(std::path::PathBuf::from).collect::<Vec<_>>());
    let system = [
        "/usr/share/vulkan/explicit_layer.d",
        "/usr/local/share/vulkan/explicit_layer.d",
        "/etc/vulkan/explicit_layer.d",
    ]
    .map(std::path::PathBuf::from);
    from_env.chain(system).map(|d| d.join("VkLayer_khronos_validation.json")).find(|p| p.is_file())
}

/// Whether `target` is the Vulkan back end's message callback.
pub fn is_validation_target(target: &str) -> bool {
    target.starts_with("wgpu_hal::vulkan")
}

/// Keep one error-severity message unless it is allowed. `message` is wgpu's text:
/// `TYPE [VUID-NAME (0xID)]\n\tmessage`, then lines starting with a tab (the objects,
/// queues and command buffers involved), which join the message before them. Returns
/// whether it was kept (so the logger shows only those).
pub fn record(message: &str) -> bool {
    let mut log = super::lock(&LOG);
    if message.starts_with('\t') {
        let kept = !log.skipping;
        if let Some(last) = log.messages.last_mut().filter(|_| kept) {
            last.push_str(message);
        }
        return kept;
    }
    log.skipping = ALLOWED.iter().any(|(id, text, _)| message.contains(id) && message.contains(text));
    if log.skipping {
        log.allowed += 1;
    } else {
        log.messages.push(message.to_string());
    }
    !log.skipping
}

/// How many allowed messages the layer has sent (every module compiled sends one while
/// the layer predates naga's SPIR-V tag): zero after compiling a kernel means the layer
/// or its message path is not working.
pub fn allowed_seen() -> usize {
    super::lock(&LOG).allowed
}

/// The messages recorded since the last call.
pub(crate) fn take() -> Vec<String> {
    std::mem::take(&mut super::lock(&LOG).messages)
}

#[cfg(test)]
mod tests {
    #[test]
    fn recorded_messages_are_taken_once_and_allowed_ones_dropped() {
        let (id, text, _) = super::ALLOWED[0];
        super::record(&format!("VALIDATION [{id} (0x6bbb14)]\n\tSPIR-V module not valid: {text}"));
        super::record("\tobjects: (type: DEVICE)");
        super::record("VALIDATION [VUID-vkCmdDispatch-None-02691 (0x1)]\n\tan unbound descriptor");
        super::record("\tobjects: (type: COMMAND_BUFFER)");
        let got = super::take();
        let ours: Vec<&String> = got.iter().filter(|m| m.contains("02691") || m.contains(id)).collect();
        assert_eq!(ours.len(), 1, "{got:?}");
        assert!(ours[0].contains("an unbound descriptor") && ours[0].ends_with("COMMAND_BUFFER)"), "{got:?}");
        assert!(super::take().iter().all(|m| !m.contains("02691")));
        assert!(super::is_validation_target("wgpu_hal::vulkan::instance"));
        assert!(!super::is_validation_target("wgpu_core::device"));
    }
}
