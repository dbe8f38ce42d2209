use super::ConfigArgs;

pub fn show(args: &ConfigArgs) -> anyhow::Result<()> {
    let c = args.load()?;
    println!("# fingerprint = {:016x}", c.fingerprint());
    print!("{}", c.to_toml());
    Ok(())
}
