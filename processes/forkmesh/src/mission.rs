//! `forkmesh up --mission`: placeholder, being written.

pub fn run(_args: crate::up::UpArgs) -> anyhow::Result<()> {
    anyhow::bail!("--mission is not built yet")
}
