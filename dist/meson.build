# dist: what a system needs to run cvrd as a service: the systemd unit, its
# environment file (listen address, data directory, token file, other
# options) and the system user it runs as (sysusers.d).  Paths inside them
# are the install locations of this configuration.
dist_conf = configuration_data()
dist_conf.set('BINDIR', get_option('prefix') / get_option('bindir'))
dist_conf.set('SYSCONFDIR', get_option('prefix') / get_option('sysconfdir'))
dist_conf.set('WEBDIR', web_install_dir)
cvrd_unit = configure_file(input : 'cvrd.service.in', output : 'cvrd.service',
  configuration : dist_conf,
  install_dir : get_option('prefix') / 'lib' / 'systemd' / 'system')
cvrd_env = configure_file(input : 'cvrd.default.in', output : 'cvrd.default',
  configuration : dist_conf)
install_data(cvrd_env, rename : 'cvrd',
  install_dir : get_option('prefix') / get_option('sysconfdir') / 'default')
install_data('cvrd.sysusers', rename : 'cvrd.conf',
  install_dir : get_option('prefix') / 'lib' / 'sysusers.d')
